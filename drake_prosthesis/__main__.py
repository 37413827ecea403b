"""``python -m drake_prosthesis`` is the ``drake-prosthesis`` command."""

import sys

from drake_prosthesis.cli import main

sys.exit(main())
