import sys

from tactic.cli import main

sys.exit(main())
