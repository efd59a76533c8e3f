"""The suite's host stall probe: fdtsmc_ros.bench.host_stalls (one probe for tests and bench).

conftest.py imports it from here and runs this file beside the ``ros`` tier.
"""

import sys

from fdtsmc_ros.bench.host_stalls import (  # noqa: F401 - conftest.py imports them from here
    PERIOD_S,
    READY,
    THRESHOLD_S,
    Stall,
    is_ready,
    main,
    read_stalls,
)

if __name__ == '__main__':
    sys.exit(main())
