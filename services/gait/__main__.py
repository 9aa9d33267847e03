"""``python -m services.gait``: run the gait service."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.gait.service import GaitService

main = service_main(GaitService)

if __name__ == "__main__":
    sys.exit(main())
