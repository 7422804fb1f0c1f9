"""Views of a run: one scene description (``scene``) and a thin adapter per viewer.

- ``scene``: what is drawn (object, rims, hand at each evaluated pose, proposals, chain, contacts, series);
- ``style``: how it looks (colours, sizes, the fixed ε and force scales);
- ``hand``: the SDH's finger polylines by MuJoCo forward kinematics, and palm transforms;
- ``rerun_view``: the scene in Rerun (``kamlog replay`` and ``kamlog run --view rerun``);
- ``foxglove_view``: the scene in Foxglove's schemas (``kamlog replay --to foxglove`` and ``--view foxglove``);
- ``live``: the observer a run hands its batches to, feeding a live viewer without ever stopping the run;
- ``live_process``: the live view in a process of its own (the default), so the run keeps its interpreter.
"""
