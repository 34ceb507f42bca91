"""Feeding accumulators from a running driver: one frame per sampled step, compiled records.

:func:`attach` wires accumulators to a driver (duck-typed: anything with
``attach``, ``frame`` and ``nsteps`` such as
:class:`~shearjam.simulate.OverdampedShear`; this module never imports the
simulator):

- an accumulator with a ``record_kind`` (:class:`~shearjam.analysis.FlowCurve`:
  ``"stress"``, :class:`~shearjam.analysis.TransverseMSD`:
  ``"nonaffine_displacement"``, :class:`~shearjam.analysis.VelocityCorrelation`:
  ``"velocity_grid"``, :class:`~shearjam.analysis.MobileClusters`: ``"mobile"``)
  is sampled inside the driver's compiled loop when the driver offers that kind
  (``record(kind, interval, callback, **accumulator.record_options(box))``,
  kinds in ``driver.record_kinds``): no return to Python per sample, batches
  handed to ``update_batch``;
- all others share one observer: at each step where some are due, **one**
  frame is built with the union of the fields those need, and each due
  accumulator consumes it.

The sampling times are those of ``driver.observe(acc, interval)`` (steps that
are multiples of the interval, step 0 included), and so are the results.
"""

__all__ = ["attach", "FrameFeeder"]

_FIRST_RECORD_KINDS = frozenset({"stress", "nonaffine_displacement"})


class FrameFeeder:
    """One frame per sampled step for several accumulators at their own intervals.

    Attach it to the driver at each of its intervals (:meth:`intervals`);
    whichever attachment fires first at a step builds the frame and feeds
    every accumulator due at that step, the others see the step done.
    """

    def __init__(self, driver):
        self.driver = driver
        self._entries = []           # (accumulator, interval, requires)
        self._last_step = None

    def add(self, accumulator, interval):
        """Feed ``accumulator`` every ``interval`` steps."""
        self._entries.append((accumulator, int(interval),
                              frozenset(getattr(accumulator, "requires", frozenset()))))

    def intervals(self):
        """The distinct intervals, steps."""
        return sorted({interval for _, interval, _ in self._entries})

    def __call__(self):
        step = self.driver.nsteps
        if step == self._last_step:
            return
        self._last_step = step
        due = [(acc, req) for acc, interval, req in self._entries if step % interval == 0]
        if not due:
            return
        frame = self.driver.frame(frozenset().union(*(req for _, req in due)))
        for acc, _ in due:
            acc.update(frame)


def attach(driver, accumulators, intervals, *, compiled=True):
    """Sample ``accumulators`` (name -> accumulator) on ``driver`` every ``intervals[name]`` steps.

    Parameters
    ----------
    driver : OverdampedShear or alike
    accumulators : dict
        Name -> accumulator.
    intervals : dict
        Name -> sampling interval, steps (>= 1).
    compiled : bool
        Use the driver's compiled records (``driver.record``) for the
        accumulators that take them; False feeds every accumulator frames
        (the reference path, same numbers to rounding).

    Returns
    -------
    dict
        Name -> ``"record"`` or ``"frame"``: how each accumulator is fed.
    """
    record = getattr(driver, "record", None) if compiled else None
    # a driver that does not list its kinds offers the two of its first version
    kinds = getattr(driver, "record_kinds", _FIRST_RECORD_KINDS) if record is not None else ()
    feeder = FrameFeeder(driver)
    how = {}
    box = None
    for name, acc in accumulators.items():
        interval = int(intervals[name])
        kind = getattr(acc, "record_kind", None)
        if kind is not None and kind in kinds:
            if box is None:
                box = driver.frame(()).box
            options = acc.record_options(box) if hasattr(acc, "record_options") else {}
            record(kind, interval, acc.update_batch, **options)
            how[name] = "record"
        else:
            feeder.add(acc, interval)
            how[name] = "frame"
    for interval in feeder.intervals():
        driver.attach(feeder, interval=interval)
    return how
