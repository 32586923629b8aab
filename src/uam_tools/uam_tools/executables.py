"""Find a package's executables the way ``ros2 run`` does: ament index -> ``lib/<pkg>/<exe>``.

No rclpy: only ``ament_index_python``, so the launcher can use it before any node exists.
"""

import os

from ament_index_python.packages import get_package_prefix, PackageNotFoundError


class ExecutableNotFound(RuntimeError):
    """A package or one of its executables is not installed where ``ros2 run`` looks."""


def executable_path(package, executable):
    """Return the path of ``executable`` of ``package`` as ``ros2 run package executable`` would.

    Args:
        package: ROS package name, e.g. ``'uam_sim'``.
        executable: executable name, e.g. ``'sim_node'``.

    Returns:
        Absolute path ``<prefix>/lib/<package>/<executable>``.

    Raises:
        ExecutableNotFound: the package is not in the ament index (is the workspace sourced?)
            or has no such executable (the message lists the ones it has).
    """
    try:
        prefix = get_package_prefix(package)
    except PackageNotFoundError:
        raise ExecutableNotFound(
            f'package {package!r} is not in the ament index (AMENT_PREFIX_PATH); '
            'source the workspace first: source scripts/env.sh') from None
    lib_dir = os.path.join(prefix, 'lib', package)
    path = os.path.join(lib_dir, executable)
    if os.path.isfile(path) and os.access(path, os.X_OK):
        return path
    available = sorted(os.listdir(lib_dir)) if os.path.isdir(lib_dir) else []
    raise ExecutableNotFound(
        f'package {package!r} has no executable {executable!r} in {lib_dir}; '
        f'it has: {", ".join(available) or "none"}')
