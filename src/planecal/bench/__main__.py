import sys

from planecal.bench.run import main

sys.exit(main())
