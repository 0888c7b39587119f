"""``python -m tsrsim`` is the ``tsrsim`` command."""
import sys

from tsrsim.cli import main

sys.exit(main())
