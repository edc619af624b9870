"""Make ``import planner`` resolve to the package, not to this test folder.

pytest puts ``tests/`` on ``sys.path`` (rootdir conftest), where ``tests/planner`` looks like a
namespace package named ``planner`` that shadows the real one; ``from planner import X``
then fails. Putting the repository root first fixes it for this folder (see docs/PLANNER.md;
the general fix is ``pythonpath = ["."]`` in pyproject's pytest options).
"""

from __future__ import annotations

import sys
from pathlib import Path

_ROOT = str(Path(__file__).resolve().parents[2])
if sys.path[:1] != [_ROOT]:
    sys.path.insert(0, _ROOT)
_mod = sys.modules.get("planner")
if _mod is not None and getattr(_mod, "__file__", None) is None:  # a namespace shadow
    for name in [n for n in sys.modules if n == "planner" or n.startswith("planner.")]:
        del sys.modules[name]
