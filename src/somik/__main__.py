"""``python -m somik`` is the ``somik`` command."""

from somik.cli import main

if __name__ == "__main__":
    main()
