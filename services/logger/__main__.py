"""``python -m services.logger``: run the logger service."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.logger.service import LoggerService

main = service_main(LoggerService)

if __name__ == "__main__":
    sys.exit(main())
