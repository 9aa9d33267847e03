"""``python -m services.synth``: run the synth service."""

from __future__ import annotations

import sys

from common.runner import service_main
from services.synth.service import SynthService

main = service_main(SynthService)

if __name__ == "__main__":
    sys.exit(main())
