import sys

from hybridfab.cli import main

sys.exit(main())
