"""``python -m sim_plant SCENARIO ...`` - see :mod:`sim_plant.cli`."""

import sys

from sim_plant.cli import main

sys.exit(main())
