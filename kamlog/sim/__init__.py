"""The grasp simulator: the Schunk SDH in MuJoCo scoring one grasp pose on one object.

It knows nothing of MCMC: :class:`kamlog.sim.grasp.GraspEvaluator` turns a pose g into an ``Evaluation``
(``kamlog.evaluation.Target``). Modules: ``objects`` (``load_object``, the entry point), ``catalogue``,
``mesh_import`` and ``model_cache`` (where objects come from), ``rims`` (rim points), ``scene`` (the
compiled MjSpec), ``grasp`` (the hand and π(g)), ``stages`` (the evaluation, stage by stage),
``approach``, ``contacts``, ``hold`` and ``quality`` (what they use), ``poses`` (normalisation and
random poses). See docs/simulation.md.
"""
