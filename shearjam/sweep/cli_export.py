"""``shearjam export-lammps SCENE.toml --out DIR``: a LAMMPS deck that runs the scene.

Writes the scene's relaxed packing as a LAMMPS data file and an input deck
(harmonic contacts, noise-free overdamped drift, ``fix deform`` shear) for
systems that outgrow one machine.  The deck writes only what the scene's
observables need (the observable registry's frame fields), at their
intervals: a dump per interval with only the columns read (``msd``: x y ix
iy; ``corr``: x y vx vy; ``mobile``: also type radius) and the stress series
``stress.dat`` for ``stress``; a stress-only scene gets no dump.  The dumps
are read back by ``shearjam analyze``.
"""

import os

from .cli_run import add_scene_flags, scene_from_args


def add_arguments(parser):
    """Add the options of ``shearjam export-lammps`` to ``parser``."""
    parser.add_argument("scene", nargs="?", help="scene file (TOML); flags override its values")
    parser.add_argument("--out", required=True, help="folder for the LAMMPS input and data file")
    parser.add_argument("--dump-every", type=int, default=None,
                        help="steps between frames of every dump (default: each observable's own "
                             "interval)")
    add_scene_flags(parser)


def export_scene(scene, out_dir, dump_every=None):
    """Relax the scene's packing and write the LAMMPS deck that runs warm-up plus production.

    Returns the :class:`~shearjam.simulate.lammps_deck.LammpsDeck` of
    :func:`shearjam.simulate.lammps_deck.export_scene_deck` (the paths written).
    """
    from ..analysis import observables
    from ..errors import InputError
    from ..simulate.lammps_deck import export_scene_deck
    from .runner import check_stability, relaxed_packing
    if dump_every is not None and dump_every < 1:
        raise InputError(f"--dump-every must be >= 1, got {dump_every}")
    requests = [(name, observables.get(name).fields, scene.interval_steps(name))
                for name in scene.observables]
    check_stability(scene)
    atoms, _ = relaxed_packing(scene)
    return export_scene_deck(atoms, out_dir, rate=scene.rate, dt=scene.dt, k=scene.k, eta=scene.eta,
                             alpha=scene.alpha, steps=scene.total_steps, dump_every=dump_every,
                             requests=requests)


def run(args):
    """Write the deck; return the exit status."""
    scene = scene_from_args(args)
    deck = export_scene(scene, args.out, args.dump_every)
    print(f"LAMMPS deck for {scene.name} ({scene.total_steps} steps) -> {args.out}")
    for name in ("input", "data", "stress"):
        path = getattr(deck, name, None)
        if path:
            print(f"  {name}: {path}")
    for path in deck.dumps:
        print(f"  dump: {path}")
    print(f"run it with:  cd {args.out} && lmp -in {os.path.basename(deck.input)}   "
          f"(MPI: mpirun -np 4 lmp -in ...)")
    for path in deck.dumps:
        print(f"analyse it with:  shearjam analyze {path} --format lammps-dump --rate {scene.rate:g} "
              f"--timestep {scene.dt:g} --json")
    return 0
