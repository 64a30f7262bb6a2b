"""`python -m engine ...` from the repository root: see engine/command_line/__init__.py."""
import sys

from .command_line import main

sys.exit(main())
