"""numba kernels with an on-disk cache that can never run stale code.

numba's own ``cache=True`` keys a cached kernel by the source file of the decorated function
only. A kernel that calls a kernel of another module, or reads a constant imported from one,
compiles that code in, and an edit there is not seen: the old machine code keeps running. Here
the cache key of a kernel is the source of its module together with the source of every
project module it imports, transitively (project modules: top-level package named ``uam_*``).
Imports are read from the source (``ast``), so constants count as well as functions, and
imports inside functions count too.

The cache files live where numba puts them (``__pycache__`` beside the module, or
``NUMBA_CACHE_DIR``); numba's version and the function's bytecode stay part of the key.
This subclasses numba's cache-locator classes (``numba.core.caching``, internal API: named
with a leading underscore before numba 0.60, without it since). Should they be missing, the
kernels are compiled without a cache (slower start, never stale).
"""

import ast
from collections.abc import Callable
import functools
import hashlib
import importlib.util
import os
import sys
import types
from typing import Any

import numba
from numba.core import caching

__all__ = ['njit_cached', 'dependency_files', 'source_fingerprint']

# Top-level packages whose modules are part of a kernel's cache key.
PROJECT_PACKAGE_PREFIX = 'uam_'


def _module_file(name: str) -> str | None:
    """Source file of module ``name`` or None (not a project module, not found, no source)."""
    if not name.split('.')[0].startswith(PROJECT_PACKAGE_PREFIX):
        return None
    module = sys.modules.get(name)
    path = getattr(module, '__file__', None) if module is not None else None
    if path is None:
        try:
            spec = importlib.util.find_spec(name)
        except (ImportError, AttributeError, ValueError):
            return None
        path = spec.origin if spec is not None else None
    if path is None or not path.endswith('.py') or not os.path.isfile(path):
        return None
    return os.path.realpath(path)


def _imported_names(path: str, module_name: str) -> frozenset[str]:
    """Module names imported anywhere in the source file ``path`` of ``module_name``.

    ``from a import b`` yields both ``a`` and ``a.b`` (b may be a submodule).
    """
    st = os.stat(path)
    return _imported_names_of_version(path, module_name, st.st_mtime_ns, st.st_size)


@functools.cache
def _imported_names_of_version(path: str, module_name: str, mtime_ns: int, size: int
                               ) -> frozenset[str]:
    """``_imported_names`` for one version (mtime, size) of the file: every kernel of a module
    shares its dependencies' parses, which otherwise cost seconds at import.
    """
    with open(path, 'rb') as f:
        tree = ast.parse(f.read(), filename=path)
    is_package = os.path.basename(path) == '__init__.py'
    package = module_name if is_package else module_name.rpartition('.')[0]
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split('.')
                base_parts = parts[:len(parts) - (node.level - 1)] if node.level > 1 else parts
                base = '.'.join(p for p in base_parts if p)
                if node.module:
                    base = f'{base}.{node.module}' if base else node.module
            else:
                base = node.module or ''
            if not base:
                continue
            names.add(base)
            names.update(f'{base}.{alias.name}' for alias in node.names if alias.name != '*')
    return frozenset(names)


def dependency_files(module_name: str) -> tuple[tuple[str, str], ...]:
    """Source files of ``module_name`` and of every project module it imports, transitively.

    Returns:
        sorted tuple of (module name, real path).
    """
    seen = {}
    todo = [module_name]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _module_file(name)
        if path is None and name == module_name:
            module = sys.modules.get(name)
            path = getattr(module, '__file__', None)
        if path is None:
            continue
        seen[name] = path
        for imported in _imported_names(path, name):
            # a name that is an attribute (function, constant) of a module is no module
            parent, _, attr = imported.rpartition('.')
            parent_module = sys.modules.get(parent)
            if parent_module is not None and hasattr(parent_module, attr) and not isinstance(
                    getattr(parent_module, attr), types.ModuleType):
                continue
            if imported not in seen:
                todo.append(imported)
    return tuple(sorted(seen.items()))


@functools.cache
def _fingerprint(files_and_stats: tuple[tuple[str, str, tuple[int, int]], ...]) -> str:
    digest = hashlib.sha256()
    for name, path, _ in files_and_stats:
        with open(path, 'rb') as f:
            source = f.read()
        digest.update(name.encode())
        digest.update(b'\0')
        digest.update(hashlib.sha256(source).digest())
    return digest.hexdigest()


def source_fingerprint(module_name: str) -> str:
    """sha256 over the sources of ``dependency_files(module_name)`` (hex string)."""
    entries = []
    for name, path in dependency_files(module_name):
        st = os.stat(path)
        entries.append((name, path, (st.st_mtime_ns, st.st_size)))
    return _fingerprint(tuple(entries))


def _caching_class(name: str) -> Any:
    return getattr(caching, name, None) or getattr(caching, '_' + name)


class _DependencyStampMixin:
    """Cache freshness = fingerprint of the module's and its project imports' sources."""

    _uam_module: str       # the kernel's module (set by the Locator of ``_locator``)

    def get_source_stamp(self) -> tuple[str, str]:
        return ('uam-dependency-sources', source_fingerprint(self._uam_module))


def _locator(base: Any) -> type[Any]:
    class Locator(_DependencyStampMixin, base):
        def __init__(self, py_func: Callable[..., Any], py_file: str) -> None:
            super().__init__(py_func, py_file)
            self._uam_module = py_func.__module__

    Locator.__name__ = f'Dependency{base.__name__}'
    return Locator


try:
    class _DependencyKeyedImpl(caching.CompileResultCacheImpl):
        _locator_classes = [_locator(_caching_class('UserProvidedCacheLocator')),
                            _locator(_caching_class('InTreeCacheLocator')),
                            _locator(_caching_class('UserWideCacheLocator'))]

    class _DependencyKeyedCache(caching.FunctionCache):
        _impl_class = _DependencyKeyedImpl
except AttributeError:   # numba's internals moved: compile without a cache
    _DependencyKeyedCache = None  # type: ignore[misc,assignment]


def njit_cached(func: Callable[..., Any] | None = None, **options: Any) -> Any:
    """``numba.njit(cache=True, **options)`` whose cache is keyed by the sources of the module
    and of every project module it imports (module docstring). Use as ``@njit_cached`` or
    ``@njit_cached(parallel=True)``.
    """
    if options.pop('cache', True) is not True:
        raise ValueError('njit_cached: the cache is always on (use numba.njit without it)')

    def wrap(f: Callable[..., Any]) -> Any:
        dispatcher = numba.njit(**options)(f)
        if _DependencyKeyedCache is not None:
            # what Dispatcher.enable_caching() does, with the dependency-keyed cache class
            dispatcher._cache = _DependencyKeyedCache(f)
        return dispatcher

    return wrap if func is None else wrap(func)
