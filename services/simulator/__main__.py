"""``python -m services.simulator``: run one rollout worker."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.simulator.service import SimulatorService

main = service_main(SimulatorService)

if __name__ == "__main__":
    sys.exit(main())
