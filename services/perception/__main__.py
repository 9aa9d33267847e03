"""``python -m services.perception``: run the perception service."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.perception.service import PerceptionService

main = service_main(PerceptionService)

if __name__ == "__main__":
    sys.exit(main())
