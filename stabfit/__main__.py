import sys

from stabfit.cli import main

sys.exit(main())
