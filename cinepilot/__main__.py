import sys

from cinepilot.cli import main

sys.exit(main())
