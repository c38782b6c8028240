import sys

from coopft_drake.cli import main

sys.exit(main())
