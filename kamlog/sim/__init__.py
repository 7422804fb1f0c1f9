"""The grasp simulator: the Schunk SDH in MuJoCo scoring one grasp pose on one object.

It knows nothing of MCMC: :class:`kamlog.sim.grasp.GraspEvaluator` turns a pose g into an ``Evaluation``.

Modules:
    objects: ``ObjectModel`` and ``load_object``, the one entry point for a catalogue name or a mesh file.
    catalogue: the named objects (docs/cli.md) as revolved wall profiles plus handles.
    mesh_import: users' meshes, checked, with CoACD convex pieces cached on disk.
    rims: the paper's rim points on a surface point cloud (s(o) > ζ).
    scene: the MjSpec of the SDH plus one object, compiled once per run (``assets/sdh.xml``).
    grasp: ``GraspEvaluator``, the evaluation of one pose (preshape, closing, the checks in order) and the
        target π(g); it orchestrates the two modules below.
    contacts: the hand–object contacts of the MjData and the merged contact set ε is computed on.
    hold: the hold stage after closing: RobWork's lift and kamlog's strict push test, their outcomes.
    quality: the Ferrari–Canny L1 ε of the grasp wrench space.
    poses: pose normalisation and uniform random poses.
"""
