"""`python -m engine ...` from the repository root: see engine/cli.py."""
import sys

from .cli import main

sys.exit(main())
