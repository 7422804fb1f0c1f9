"""Views of a run: one scene description (``scene``) and a thin adapter per viewer.

- ``scene``: what is drawn (object, rims, hand at each evaluated pose, proposals, chain, contacts, series);
- ``style``: how it looks (colours, sizes, the fixed ε and force scales);
- ``hand``: the SDH's finger polylines by MuJoCo forward kinematics, and palm transforms;
- ``rerun_view``: the scene in Rerun (``kamlog replay`` and ``kamlog run --view rerun``);
- ``foxglove_view``: the scene in Foxglove's schemas (``kamlog replay --to foxglove`` and ``--view foxglove``);
- ``live``: the live views a run hands its recorder's calls to (by default in a process of their own), which
  never stop the run.
"""
