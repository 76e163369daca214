"""
A `ros2 run` fallback for machines without ros2cli, installed as the console script `ros2`.

Where ros2cli is importable (a full ROS 2 install) it hands the whole command line over to the
real `ros2`, so nothing changes there. Elsewhere it implements the subset this project needs,
resolving executables exactly as ros2run does:

- the package's prefix is the first entry of AMENT_PREFIX_PATH whose ament index has
  ``share/ament_index/resource_index/packages/<package>``;
- the executable is the file named ``<executable>`` under ``<prefix>/lib/<package>/`` (searched
  recursively, folders starting with ``.`` skipped) that has its executable bit set;
- the errors read as ros2cli's: ``Package '<package>' not found``, ``No executable found``,
  ``Multiple executables found:``.

Unlike ros2run, which waits on the executable as a child, the fallback replaces itself with the
executable (``exec``), so SIGINT and SIGTERM sent to the `ros2 run` process reach the node itself.

Supported: ``ros2 run [--prefix CMD] <package> <executable> [args...]``,
``ros2 pkg prefix <package>``, ``ros2 pkg executables [<package>]``, ``ros2 pkg list``.
Set ``NIDM_ROS2_FALLBACK=1`` to use the fallback even where ros2cli is importable.
No rclpy: this module imports only the standard library.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
import importlib.util
import os
from pathlib import Path
import shlex
import sys

PACKAGE_MARKERS = Path('share', 'ament_index', 'resource_index', 'packages')
"""Where, below a prefix, the ament index registers a package (one empty file per package)."""
FORCE_FALLBACK_VARIABLE = 'NIDM_ROS2_FALLBACK'
"""Environment variable: when '1', never hand over to ros2cli."""
SUPPORTED_COMMANDS = ('run', 'pkg')
"""The ros2 commands the fallback implements."""
HANDOVER_VARIABLE = '_NIDM_ROS2_HANDED_OVER'
"""Set before handing over, so a chain of fallbacks cannot hand over in a loop."""


class Ros2RunError(Exception):
    """Base class of the lookup errors; str(error) is the message ros2cli prints."""


class AmentPrefixPathNotSet(Ros2RunError):
    """AMENT_PREFIX_PATH is unset or empty, so no package can be found."""


class PackageNotFound(Ros2RunError):
    """No prefix on AMENT_PREFIX_PATH registers the package."""

    def __init__(self, package_name: str):
        """:param package_name: the package looked for."""
        super().__init__(f"Package '{package_name}' not found")
        self.package_name = package_name


class ExecutableNotFound(Ros2RunError):
    """The package has no executable file of that name under lib/<package>/."""

    def __init__(self, package_name: str, executable_name: str):
        """
        Say which executable of which package was looked for.

        :param package_name: the package searched.
        :param executable_name: the executable looked for.
        """
        super().__init__('No executable found')
        self.package_name = package_name
        self.executable_name = executable_name


class MultipleExecutables(Ros2RunError):
    """More than one executable file of that name under lib/<package>/."""

    def __init__(self, paths: Sequence[Path]):
        """:param paths: every match."""
        super().__init__('Multiple executables found:' + ''.join(f'\n- {p}' for p in paths))
        self.paths = list(paths)


def ament_prefixes(environment: dict[str, str] | None = None) -> list[Path]:
    """
    Return the prefixes on AMENT_PREFIX_PATH, in search order.

    :param environment: the environment to read (default: os.environ).
    :raises AmentPrefixPathNotSet: when the variable is unset or empty.
    """
    value = (os.environ if environment is None else environment).get('AMENT_PREFIX_PATH', '')
    prefixes = [Path(p) for p in value.split(os.pathsep) if p]
    if not prefixes:
        raise AmentPrefixPathNotSet(
            'AMENT_PREFIX_PATH is not set or empty: source your ROS 2 setup or, here, `. scripts/env.sh`')
    return prefixes


def package_prefix(package_name: str, prefixes: Sequence[Path] | None = None) -> Path:
    """
    Return the install prefix of a package, as ament_index_python.get_package_prefix finds it.

    :param package_name: the package.
    :param prefixes: where to search (default: AMENT_PREFIX_PATH).
    :raises PackageNotFound: when no prefix registers it.
    """
    for prefix in ament_prefixes() if prefixes is None else prefixes:
        if (prefix / PACKAGE_MARKERS / package_name).is_file():
            return prefix
    raise PackageNotFound(package_name)


def package_names(prefixes: Sequence[Path] | None = None) -> dict[str, Path]:
    """Every registered package and its prefix (the first prefix wins), sorted by name."""
    found: dict[str, Path] = {}
    for prefix in ament_prefixes() if prefixes is None else prefixes:
        index = prefix / PACKAGE_MARKERS
        if index.is_dir():
            for marker in index.iterdir():
                if marker.is_file() and not marker.name.startswith('.'):
                    found.setdefault(marker.name, prefix)
    return dict(sorted(found.items()))


def executable_paths(package_name: str, prefixes: Sequence[Path] | None = None) -> list[Path]:
    """
    Every executable file under <prefix>/lib/<package>/, in ros2run's order.

    :param package_name: the package.
    :param prefixes: where to search (default: AMENT_PREFIX_PATH).
    :raises PackageNotFound: when no prefix registers the package.
    """
    base = package_prefix(package_name, prefixes) / 'lib' / package_name
    paths = []
    for folder, subfolders, files in os.walk(base):
        subfolders[:] = sorted(d for d in subfolders if not d.startswith('.'))
        for name in sorted(files):
            path = Path(folder, name)
            if os.access(path, os.X_OK):
                paths.append(path)
    return paths


def executable_path(package_name: str, executable_name: str,
                    prefixes: Sequence[Path] | None = None) -> Path:
    """
    Return the executable `ros2 run <package> <executable>` runs.

    :param package_name: the package.
    :param executable_name: the file name of the executable.
    :param prefixes: where to search (default: AMENT_PREFIX_PATH).
    :raises PackageNotFound: when no prefix registers the package.
    :raises ExecutableNotFound: when lib/<package>/ has no executable file of that name (a file
        without the executable bit does not count, as in ros2run).
    :raises MultipleExecutables: when it has several.
    """
    matches = [p for p in executable_paths(package_name, prefixes) if p.name == executable_name]
    if not matches:
        raise ExecutableNotFound(package_name, executable_name)
    if len(matches) > 1:
        raise MultipleExecutables(matches)
    return matches[0]


def ros2cli_available() -> bool:
    """Whether the real ros2cli can be handed the command line."""
    if os.environ.get(FORCE_FALLBACK_VARIABLE) == '1' or os.environ.get(HANDOVER_VARIABLE) == '1':
        return False
    return importlib.util.find_spec('ros2cli') is not None


def hand_over_to_ros2cli(argv: Sequence[str]) -> None:
    """Replace this process with the real `ros2` (ros2cli.cli.main), passing argv on unchanged."""
    os.environ[HANDOVER_VARIABLE] = '1'
    code = 'import sys; sys.argv[0] = "ros2"; from ros2cli.cli import main; sys.exit(main())'
    os.execv(sys.executable, [sys.executable, '-c', code, *argv])


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='ros2', description='ros2 run fallback of nidm_ros (ros2cli is not installed here).')
    commands = parser.add_subparsers(dest='command', metavar='Commands:')
    run = commands.add_parser('run', help='Run a package specific executable')
    run.add_argument('--prefix', help='Prefix command, which should go before the executable. '
                                      'Command must be wrapped in quotes if it contains spaces '
                                      "(e.g. --prefix 'gdb -ex run --args').")
    run.add_argument('package_name', help='Name of the ROS package')
    run.add_argument('executable_name', help='Name of the executable')
    run.add_argument('argv', nargs=argparse.REMAINDER, help='Pass arbitrary arguments to the executable')
    pkg = commands.add_parser('pkg', help='Various package related sub-commands')
    verbs = pkg.add_subparsers(dest='verb', metavar='Commands:', required=True)
    prefix = verbs.add_parser('prefix', help='Output the prefix path of a package')
    prefix.add_argument('package_name', help='The package name')
    executables = verbs.add_parser('executables', help='Output a list of package specific executables')
    executables.add_argument('package_name', nargs='?', help='The package name')
    executables.add_argument('--full-path', action='store_true', help='Output the full path')
    verbs.add_parser('list', help='Output a list of available packages')
    return parser


def _print_executables(package_name: str, full_path: bool) -> None:
    for path in executable_paths(package_name):
        print(path if full_path else f'{package_name} {path.name}')


def main(argv: Sequence[str] | None = None) -> int | str:
    """
    Run `ros2 ...`: hand over to ros2cli where it exists, else run the fallback.

    :param argv: the arguments after `ros2` (default: sys.argv[1:]).
    :return: the exit status, or an error message (sys.exit prints it and exits 1), as ros2cli.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    if ros2cli_available():
        hand_over_to_ros2cli(argv)
    parser = _parser()
    if argv and not argv[0].startswith('-') and argv[0] not in SUPPORTED_COMMANDS:
        return (f"'ros2 {argv[0]}' needs ros2cli, which is not installed here; this fallback "
                f"supports only: {', '.join('ros2 ' + c for c in SUPPORTED_COMMANDS)}")
    args = parser.parse_args(argv)
    try:
        if args.command == 'run':
            path = executable_path(args.package_name, args.executable_name)
            command = [str(path), *args.argv]
            if args.prefix is not None:
                command = shlex.split(args.prefix) + command
            sys.stdout.flush()
            sys.stderr.flush()
            try:
                os.execvp(command[0], command)
            except OSError as error:
                return f'Could not run {command[0]}: {error.strerror}'
        if args.command == 'pkg':
            if args.verb == 'prefix':
                print(package_prefix(args.package_name))
            elif args.verb == 'list':
                print('\n'.join(package_names()))
            elif args.package_name is not None:
                _print_executables(args.package_name, args.full_path)
            else:
                for name in package_names():
                    _print_executables(name, args.full_path)
            return 0
    except Ros2RunError as error:
        return str(error)
    parser.print_help()
    return 0


def console_main() -> None:
    """Entry point of the `ros2` console script."""
    sys.exit(main())


if __name__ == '__main__':
    console_main()
