import sys

from robomorph.shared.cli import main

sys.exit(main())
