"""The ``lifelong-manip`` command."""

import sys


def main(argv: list[str] | None = None) -> int:
    """Run the command line interface."""
    return 0


if __name__ == "__main__":
    sys.exit(main())
