"""FireWorld's live-spot index (issue 14, env speed) against a recount over every spot ever born.

The world keeps its live spots and their motion columns instead of filtering all spots per query;
a second computation: the per-spot ``alive`` flags and ``_Spot.position`` after every advance and
drop of a seeded run with spotting, burn-outs and retardant kills.
"""

import numpy as np

from contracts.scenario import load_scenario
from models.world import DropFootprint, FireWorld


def test_live_spots_and_positions_equal_the_recount_over_all_spots():
    sc = load_scenario("paper")
    world = FireWorld(sc, seed=3)
    rng = np.random.default_rng(0)
    n_out = n_born = 0
    for step in range(300):
        world.advance_to(world.t_s + float(rng.uniform(1.0, 40.0)))
        spots = list(world._spots.values())
        live = [sp for sp in spots if sp.alive]
        assert world.alive_ids() == [sp.id for sp in live]
        assert world.n_alive == len(live) and world.all_out() == (not live)
        ids, xy = world.positions()
        assert ids.tolist() == [sp.id for sp in live]
        assert np.array_equal(xy, np.array([sp.position(world.t_s) for sp in live]).reshape(-1, 2))
        skip = {int(i) for i in ids[::3]}
        ids2, xy2 = world.positions(exclude=skip)
        assert ids2.tolist() == [sp.id for sp in live if sp.id not in skip]
        assert np.array_equal(xy2, xy[[i not in skip for i in ids.tolist()]])
        if live and step % 4 == 0:  # retardant on a live spot: some die, the index must follow
            x, y = xy[int(rng.integers(0, len(live)))]
            world.apply_drop(DropFootprint(float(x), float(y), float(rng.uniform(0, 6.28)), 120.0, 40.0))
        n_out, n_born = world.n_out, world.n_born
    assert n_out > 5 and n_born > len(world.alive_ids())  # deaths and births both happened
