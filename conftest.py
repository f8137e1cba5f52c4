"""Root pytest configuration: ``pytest --nbmake notebooks`` runs the notebooks at a small size.

pytest imports this file before nbmake starts any kernel, and the kernels inherit the
environment, so every notebook sees ``DRILLJAX_NOTEBOOK_QUICK=1`` and uses short runs,
coarse maps and a small fit (see the ``QUICK`` cell near the top of each notebook).
The stored outputs come from a full run (the variable unset).
"""

import os

os.environ["DRILLJAX_NOTEBOOK_QUICK"] = "1"
