"""``python -m steadyaim.servo [FILE] [--out DIR] [--json]``: identify the bench gimbal plant."""

from .identify import main

raise SystemExit(main())
