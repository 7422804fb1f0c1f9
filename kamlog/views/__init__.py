"""Views of a run: one scene description (``scene``) and a thin adapter per viewer.

- ``scene``: what is drawn (object, rims, hand at each evaluated pose, proposals, chain, contacts, series);
- ``rerun_view``: the scene in Rerun (``kamlog replay`` and ``kamlog run --view rerun``);
- ``foxglove_view``: the scene in Foxglove's schemas (``kamlog replay --to foxglove`` and ``--view foxglove``);
- ``live``: the observer a run hands its batches to, feeding a live viewer without ever stopping the run.
"""
