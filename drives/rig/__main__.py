import sys

from drives.rig.rig import main

sys.exit(main())
