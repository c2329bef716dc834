"""Synthetic robots that produce raw sensor streams and write bags (docs/simulator.md).

Public API (import from the submodules; this package imports nothing heavy)::

    from ikt_ros.sim.session import simulate, simulate_trials, select_objects, read_object_list
    from ikt_ros.sim.bag import write_bag
    from ikt_ros.sim.robots import sim_robot

    for segment in simulate("ur5", objects, behaviors, trials=5, seed=0):   # SimSegment
        segment.effort, segment.force, segment.audio, segment.events(), segment.to_trial()
"""
