"""``python -m services.learner``: run the learner service."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.learner.service import LearnerService

main = service_main(LearnerService)

if __name__ == "__main__":
    sys.exit(main())
