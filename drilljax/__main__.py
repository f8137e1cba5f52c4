"""``python -m drilljax``: the same as the ``drilljax`` command."""

from drilljax.cli import main

raise SystemExit(main())
