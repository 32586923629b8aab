"""Markdown to a stand-alone HTML page, with Python-Markdown (tables, fenced code).

A Markdown image alone in its paragraph becomes a ``<figure>`` with its alt text as the
caption, so the captions of the report's figures show in the HTML as they do in the Markdown.
"""

import html
import xml.etree.ElementTree as ElementTree

import markdown
from markdown.extensions import Extension
from markdown.treeprocessors import Treeprocessor

STYLE = ('body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}'
         'table{border-collapse:collapse;margin:1em 0;font-size:0.85em}'
         'td,th{border:1px solid #bbb;padding:3px 6px}th{background:#eee}'
         'img{max-width:100%}figcaption{font-size:0.85em;color:#444}')


class _FigureProcessor(Treeprocessor):
    """<p><img alt="caption"></p> -> <figure><img><figcaption>caption</figcaption></figure>."""

    def run(self, root: ElementTree.Element) -> ElementTree.Element:
        for element in root.iter():
            for index, child in enumerate(list(element)):
                if (child.tag == 'p' and len(child) == 1 and child[0].tag == 'img'
                        and not (child.text or '').strip()
                        and not (child[0].tail or '').strip()):
                    figure = ElementTree.Element('figure')
                    image = child[0]
                    image.tail = None
                    figure.append(image)
                    caption = ElementTree.SubElement(figure, 'figcaption')
                    caption.text = image.get('alt', '')
                    figure.tail = child.tail
                    element.remove(child)
                    element.insert(index, figure)
        return root


class _FigureExtension(Extension):
    def extendMarkdown(  # noqa: N802 - the library's method name
            self, md: markdown.Markdown) -> None:
        md.treeprocessors.register(_FigureProcessor(md), 'report_figures', 5)


def to_html(text: str, title: str) -> str:
    """A complete HTML document of the Markdown ``text``."""
    body = markdown.markdown(text, extensions=['tables', 'fenced_code', _FigureExtension()],
                             output_format='html')
    return (f'<!DOCTYPE html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}'
            f'</title><style>{STYLE}</style></head><body>\n{body}\n</body></html>\n')
