import sys

try:
    from .cli import main
except KeyboardInterrupt:   # Ctrl-C while the command line itself imports: the same one line as later
    print("interrupted (Ctrl-C): stopped, no partial files written", file=sys.stderr)
    sys.exit(130)

sys.exit(main())
