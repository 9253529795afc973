"""``python -m petsheet`` is the ``petsheet`` command."""
import sys

from .cli import main

sys.exit(main())
