"""The ``relpose`` command (and ``python -m relpose``): the Rust core's command line, run
inside this interpreter, with this interpreter's ONNX Runtime. ``relpose --help`` lists the
subcommands; exit codes are the binary's (0 ok, 1 error, 2 usage, 3 input left out under
--keep-going, 130 Ctrl-C).
"""

import sys

from relpose._relpose import run_cli


def main() -> None:
    """Runs the command line on ``sys.argv`` and exits with its code."""
    try:
        code = run_cli(["relpose", *sys.argv[1:]])
    except KeyboardInterrupt:
        code = 130
    sys.stdout.flush()
    sys.exit(code)


if __name__ == "__main__":
    main()
