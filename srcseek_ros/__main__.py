"""``python -m srcseek_ros NAME [args]``: run one of the package's executables."""

import importlib
import sys

from srcseek_ros.executables import EXECUTABLES


def main(argv=None) -> int:
    """Dispatch to the executable named by the first argument."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ('-h', '--help'):
        names = ', '.join(sorted(EXECUTABLES))
        print(f'usage: python -m srcseek_ros NAME [args]\nNAME is one of: {names}')
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in EXECUTABLES:
        print(f'srcseek_ros: unknown executable {name!r}; one of {sorted(EXECUTABLES)}',
              file=sys.stderr)
        return 2
    module = importlib.import_module(EXECUTABLES[name])
    sys.argv = [f'srcseek_ros {name}'] + rest
    result = module.main(rest)
    return int(result or 0)


if __name__ == '__main__':
    sys.exit(main())
