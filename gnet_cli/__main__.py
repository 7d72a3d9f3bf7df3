import sys

from gnet_cli import main

sys.exit(main())
