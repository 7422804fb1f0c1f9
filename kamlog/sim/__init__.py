"""The grasp simulator: the Schunk SDH in MuJoCo scoring one grasp pose on one object.

It knows nothing of MCMC: :class:`kamlog.sim.grasp.GraspEvaluator` turns a pose g into an ``Evaluation``.

Modules:
    objects: ``ObjectModel`` and ``load_object``, the one entry point for a catalogue name or a mesh file.
    catalogue: the named objects of DESIGN.md as revolved wall profiles plus handles.
    mesh_import: users' meshes, checked, with CoACD convex pieces cached on disk.
    rims: the paper's rim points on a surface point cloud (s(o) > ζ).
    scene: the MjSpec of the SDH plus one object, compiled once per run (``assets/sdh.xml``).
    grasp: the evaluation of one pose (preshape, closing, contacts, hold test) and the target π(g).
    quality: the Ferrari–Canny L1 ε of the grasp wrench space.
    poses: pose normalisation and uniform random poses.
"""
