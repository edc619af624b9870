"""Make ``import estimators`` find the package, not this test folder, under a bare ``pytest``.

pytest puts ``tests/`` on ``sys.path``, where ``tests/estimators`` (no ``__init__``) would
otherwise be taken as a namespace package named ``estimators`` before the editable install's
finder is asked. ``python -m pytest`` (the Makefile) has the repository root on the path anyway.
"""

import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parents[2])
if _ROOT not in sys.path:
    sys.path.insert(0, _ROOT)
