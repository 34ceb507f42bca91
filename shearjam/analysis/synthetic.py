"""Synthetic sheared trajectories with known answers, to check an analysis pipeline.

:func:`sheared_random_walks` moves independent particles by Brownian
non-affine displacements (diffusivity ``D``, so ``Delta^2 = 2 D tau`` and
``D/rate`` are known exactly) on top of the affine flow ``u = rate * y``, in a
Lees-Edwards cell whose tilt grows with the strain and is flipped by ``Lx``
whenever it leaves ``[-Lx/2, Lx/2]``, exactly as LAMMPS does; image flags
follow LAMMPS's convention (``x + ix Lx + iy xy`` continuous across flips).
Write the frames with :func:`~shearjam.analysis.write_lammps_dump` to test a
reader end to end.
"""

import numpy as np

from ..frame import Frame
from ..system import wrap_positions


def sheared_random_walks(n_particles, n_frames, *, box_length=10.0, rate=0.01, frame_time=1.0,
                         diffusivity=0.01, start_strain=0.0, seed=0, images=True,
                         true_displacements=False):
    """Yield frames of random walks under affine shear in a flipping sheared cell.

    Parameters
    ----------
    n_particles, n_frames : int
    box_length : float
        L (square cell), d0.
    rate : float
        Shear rate, 1/t0.
    frame_time : float
        Time between frames, t0; ``step`` counts frames.
    diffusivity : float
        D of each non-affine displacement component, d0^2/t0.
    start_strain : float
        Accumulated strain (and tilt ``start_strain * L``, remapped) at frame 0.
    seed : int
    images : bool
        Fill ``Frame.image`` (else frames carry only wrapped positions).
    true_displacements : bool
        Put the exact non-affine displacement since frame 0 into
        ``frame.info['true_nonaffine']`` (for tests).

    Yields
    ------
    Frame
        Wrapped positions, box with the remapped tilt, time, strain, ids,
        velocities (non-affine part of the last step over ``frame_time``).
    """
    rng = np.random.default_rng(seed)
    L = float(box_length)
    xu = rng.uniform(0, L, n_particles)
    yu = rng.uniform(0, L, n_particles)
    na = np.zeros((n_particles, 2))
    step_sd = np.sqrt(2.0 * diffusivity * frame_time)
    ids = np.arange(1, n_particles + 1)
    vel = np.zeros((n_particles, 2))
    for k in range(n_frames):
        if k:
            d = rng.normal(0.0, step_sd, size=(n_particles, 2))
            y_new = yu + d[:, 1]
            # trapezoidal affine advection: the definition the unwrapper inverts
            xu = xu + rate * frame_time * 0.5 * (yu + y_new) + d[:, 0]
            yu = y_new
            na += d
            vel = d / frame_time
        strain = start_strain + rate * frame_time * k
        tilt = strain * L
        xy = tilt - np.round(tilt / L) * L
        wrapped, image = wrap_positions(np.column_stack([xu, yu]), (L, L, float(xy)))
        info = {"true_nonaffine": na.copy()} if true_displacements else {}
        yield Frame(positions=wrapped, box=(L, L, float(xy)), time=k * frame_time,
                    strain=strain, step=k, ids=ids,
                    image=image if images else None,
                    velocities=vel.copy(), info=info)
