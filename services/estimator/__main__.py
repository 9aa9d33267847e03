"""``python -m services.estimator``: run the estimator service."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.estimator.service import EstimatorService

main = service_main(EstimatorService)

if __name__ == "__main__":
    sys.exit(main())
