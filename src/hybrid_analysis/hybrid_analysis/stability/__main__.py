"""``python -m hybrid_analysis.stability``: the stability tool's command line."""

import sys

from hybrid_analysis.stability.cli import main

sys.exit(main())
