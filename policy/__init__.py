"""High-level decision making (paper Sec. IV): MA-POSMDP environment, MA-SARTSA, baselines.

The ground station uses ``load_policy(spec, scenario).act(inp, rng)`` with an
:class:`ObservationInput` built from its own tracks (see `policy.encoding`).
"""

from .api import PolicyError, SartsaPolicy, load_policy
from .encoding import (
    KnownFire,
    MapSpec,
    ObservationInput,
    TankerInfo,
    action_map,
    action_options,
    encode_observation,
)

__all__ = [
    "PolicyError",
    "SartsaPolicy",
    "load_policy",
    "KnownFire",
    "MapSpec",
    "ObservationInput",
    "TankerInfo",
    "action_map",
    "action_options",
    "encode_observation",
]
