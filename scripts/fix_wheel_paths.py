"""Rewrite the build machine's paths baked into the ROS 2 wheels' exported CMake files.

Some wheels export targets whose INTERFACE_INCLUDE_DIRECTORIES name the interpreter and numpy
of the machine that built them (``/opt/python/cp311-cp311/include/python3.11`` and
``/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include``). CMake refuses a
target that includes a non-existent path, so building any message package fails. This replaces
them with this venv's interpreter include directory and ``numpy.get_include()``. Idempotent: a
second run finds nothing to change.

Usage: python fix_wheel_paths.py VENV
"""

import pathlib
import re
import sys
import sysconfig

# /opt/python/cp3XY-cp3XY/include/python3.XY  and  .../site-packages/numpy/(_)core/include
PYTHON_INCLUDE = re.compile(r'/opt/python/cp3\d+-cp3\d+t?/include/python3\.\d+t?')
NUMPY_INCLUDE = re.compile(
    r'/opt/python/cp3\d+-cp3\d+t?/lib/python3\.\d+t?/site-packages/numpy/_?core/include')


def main(venv):
    import numpy

    python_include = sysconfig.get_paths()['include']
    numpy_include = numpy.get_include()
    changed = 0
    for path in pathlib.Path(venv, 'share').rglob('*.cmake'):
        text = path.read_text(encoding='utf-8', errors='surrogateescape')
        if '/opt/python/' not in text:
            continue
        fixed = NUMPY_INCLUDE.sub(numpy_include, text)
        fixed = PYTHON_INCLUDE.sub(python_include, fixed)
        if fixed != text:
            path.write_text(fixed, encoding='utf-8', errors='surrogateescape')
            changed += 1
    print(f'[setup] wheel path fix: {changed} CMake files rewritten '
          f'(python include {python_include}, numpy include {numpy_include})')
    return 0


if __name__ == '__main__':
    sys.exit(main(sys.argv[1]))
