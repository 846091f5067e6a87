"""``python -m apogen``: the command line."""
import sys

from apogen.cli import main

sys.exit(main())
