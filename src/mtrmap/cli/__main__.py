import sys

from mtrmap.cli import main

sys.exit(main())
