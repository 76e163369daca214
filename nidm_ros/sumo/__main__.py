"""`python -m nidm_ros.sumo PLAIN_DIR OUT.net.xml`: regenerate a kept SUMO network from its plain XML."""

from pathlib import Path
import sys

from nidm_ros.sumo.config import SumoError
from nidm_ros.sumo.net import PLAIN_FILES, write_network


def main(args: list[str] | None = None) -> int:
    """Write PLAIN_DIR/OUT.net.xml with netconvert (0, or 2 with one line on stderr)."""
    args = sys.argv[1:] if args is None else args
    if len(args) != 2 or not (Path(args[0]) / PLAIN_FILES['edge-files']).is_file():
        plain = ', '.join(PLAIN_FILES.values())
        print(f'usage: python -m nidm_ros.sumo PLAIN_DIR OUT.net.xml (PLAIN_DIR holds {plain})', file=sys.stderr)
        return 2
    try:
        print(write_network(Path(args[0]), Path(args[0]) / args[1]))
    except SumoError as error:
        print(f'nidm_ros.sumo: {error}', file=sys.stderr)
        return 2
    return 0


if __name__ == '__main__':
    sys.exit(main())
