"""`python -m pifhands`: the command line."""
import sys

from pifhands.cli.main import main

sys.exit(main())
