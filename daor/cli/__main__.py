import sys

from daor.cli import main

sys.exit(main())
