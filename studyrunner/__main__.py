import sys

from studyrunner.cli.main import main

sys.exit(main())
