"""The trajectory controller of the seed paper (section 4), pure and clock-free.

``geometry`` (segments, corner arcs, projections) -> ``planner`` (speed plan along the route) ->
``fsm`` (Fig. 10: HOVER / STRAIGHT / TURN references) -> ``midlevel`` (Fig. 11 cascade to PCMD
fractions); ``controller.TrajectoryController`` ties them together with a ``ControllerProfile``;
``closed_loop.fly`` runs it against the simplified model without any protocol, for tuning and tests.
"""
