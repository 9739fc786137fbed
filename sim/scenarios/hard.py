"""The hard scenarios: traffic events that prediction must foresee, from the seed (:mod:`sim.events`).

==================  ==================================================================
cut-in              highway: every 4-7 s a driver beside the ego, 1-20 m ahead, cuts in (only
                    where braking at 4 m/s^2 from its first move avoids it, sim.events)
braking             highway at 1.5 x traffic: every 4-7 s the ego's leader brakes toward a
                    standstill for 2.5 s
merge-dense         merge at twice the traffic, every driver aggressive, and every 3-5 s a driver
                    beside the ego (main road or ramp) forces its way in, as in cut-in
sumo-cut-in         sumo-highway at 2 x traffic, all aggressive, cut-ins every 3-5 s whose drivers
                    brake at 4 m/s^2 for 4 s as they move in (survivable at 5 m/s^2; SUMO
                    changeSublane, no checks, and slowDown)
sumo-braking        sumo-highway at 2 x traffic, all aggressive, every 3-5 s the ego's leader brakes
                    at 8 m/s^2 for 2 s (SUMO slowDown, the driver's deceleration limit raised)
==================  ==================================================================

Each is its parent scenario plus events; all options of the parent apply. Their calibration
(how often each mode collides at fault) is in the README. Revision 2 (``braking``, ``merge-dense``,
``sumo-cut-in``) tuned the events to the calibration bands: with the Gauss-Newton planner ``braking``'s
``static`` and ``merge-dense``'s ``cv`` collided too rarely, and SUMO's smooth cut-ins were foreseen
by a constant-velocity guess; a driver who brakes as it cuts in is not. The SUMO scenarios inherit
SUMO revision 2 (the drivers' speed factors take effect), so ``sumo-braking`` is at 2 and
``sumo-cut-in`` at 3.
"""

from __future__ import annotations

from sim.events import EventPlan
from sim.scenarios.highway import Highway
from sim.scenarios.merge import Merge
from sim.scenarios.sumo_highway import SumoHighway

CUT_IN = EventPlan("cut-in", first=(2.0, 4.0), every=(4.0, 7.0), duration=3.0, survivable_decel=4.0)
BRAKING = EventPlan("brake", first=(2.0, 4.0), every=(4.0, 7.0), duration=2.5, brake_speed=0.0, decel=6.0)
# the merge's drivers force their way in at short gaps, more often than on the highway
MERGE_CUT_IN = EventPlan("cut-in", first=(2.0, 3.0), every=(3.0, 5.0), duration=3.0, survivable_decel=4.0)
# SUMO's drivers keep larger gaps and change lanes more gently than highway-env's: twice the traffic,
# all aggressive, more frequent events, leaders that brake as hard as a car can (SUMO's emergency
# deceleration is 9 m/s^2), cut-ins survivable at 5 m/s^2 (highway-env's at 4: its planner falls back
# more often there, and the oracle must survive) whose drivers brake as they move in (a smooth SUMO
# lane change alone is foreseen by a constant-velocity guess)
SUMO_CUT_IN = EventPlan("cut-in", first=(2.0, 3.0), every=(3.0, 5.0), duration=4.0, cut_in_decel=4.0)
SUMO_BRAKING = EventPlan("brake", first=(2.0, 3.0), every=(3.0, 5.0), duration=2.0, brake_speed=0.0, decel=8.0)


def _hard(cls_name: str, base: type, name: str, plan: EventPlan | None, revision: int | None = None,
          **config) -> type:
    """``base`` with a name, the events of ``plan``, its ``revision`` (default: the base's) and 20 s episodes
    (config overrides on top)."""
    scenario_config = {**base.scenario_config, "duration": 20.0, **config}
    return type(cls_name, (base,), {"name": name, "event_plan": plan, "scenario_config": scenario_config,
                                    "revision": base.revision if revision is None else revision,
                                    "__module__": __name__, "__qualname__": cls_name,
                                    "__doc__": f"``{name}``: {base.name} with {plan.kind if plan else 'no'} events."})


CutIn = _hard("CutIn", Highway, "cut-in", CUT_IN)
Braking = _hard("Braking", Highway, "braking", BRAKING, revision=2, density=1.5)
MergeDense = _hard("MergeDense", Merge, "merge-dense", MERGE_CUT_IN, revision=2, density=2.0, mix="aggressive",
                   duration=Merge.scenario_config["duration"])
SumoCutIn = _hard("SumoCutIn", SumoHighway, "sumo-cut-in", SUMO_CUT_IN, revision=3, density=2.0, mix="aggressive")
SumoBraking = _hard("SumoBraking", SumoHighway, "sumo-braking", SUMO_BRAKING, density=2.0, mix="aggressive")
