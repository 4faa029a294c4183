"""Every numba kernel of flowseq, one module per stage of the hot path.

The classes around them (``DragForce``, ``Sampler``, the tracker, the
readers) validate their input once and call a kernel here; a kernel is a
small function over arrays and scalars that does not raise: it writes a
per-particle status (:mod:`flowseq.status`) that the caller turns into an
error naming the particle.
"""
