import sys

from lgp_binpick.cli import main

sys.exit(main())
