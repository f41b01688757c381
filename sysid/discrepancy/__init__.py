"""The discrepancy workflow: where model and data disagree, which effect is missing.

Pipeline (``docs/discrepancy.md`` has the design and the measured figures), one module per stage:

1. **Replay** (:mod:`~sysid.discrepancy.replay`, on the compiled loops of :mod:`~sysid.discrepancy.kernels`):
   the model is driven by the logged pilot commands over short re-initialised horizons (multiple shooting, 1 s
   by default). Each horizon's rigid-body initial state is fitted to the noisy tracker readings by
   Gauss-Newton, with the output sensitivities of the kernel's per-frame linearisation. The residual is
   measured minus replayed output (NED position, Euler angles) per channel.
2. **Localise** (:mod:`~sysid.discrepancy.localise`, with :mod:`~sysid.discrepancy.statistics`): per channel
   RMS, excess over the tracker noise floor, fit %, Ljung-Box whiteness, correlation with the inputs; per time
   window and per frequency band; and the correlation of the residual with a library of state and input terms
   acting as extra accelerations (:mod:`~sysid.discrepancy.terms`).
3. **Name** (:mod:`~sysid.discrepancy.scoring`, :mod:`~sysid.discrepancy.fit`): every effect switched off in the
   parameters is a candidate (:mod:`~sysid.discrepancy.candidates`). Its physical parameters are fitted on the
   training horizons (variable projection: the horizon initial states are eliminated), the fitted model is
   replayed on held-out horizons, and it is scored by the held-out log-likelihood gain minus a BIC penalty. A
   candidate is named only when its held-out improvement is significant (paired t-test over horizons), its
   score is positive and it explains at least half of the excess error of the channel it acts on. Only the
   candidates whose linearised prediction could make them the named one are fitted in full
   (:mod:`~sysid.discrepancy.screen`).
4. **Add** / 5. **Show** / 6. **Repeat** (:func:`run`, :mod:`~sysid.discrepancy.workflow`): the named effect is
   switched on with its fitted values and the search repeats, up to ``max_effects``; a residual still flagged
   afterwards is reported as unexplained, with a sparse regression (:func:`sparse_regression`, STLSQ with
   t-statistic thresholding) of the residual acceleration over the library, as equations. What the flight
   could have shown: :mod:`~sysid.discrepancy.excitation`. The result and its JSON:
   :mod:`~sysid.discrepancy.results`; the files written: :mod:`~sysid.discrepancy.report`; the command:
   :mod:`~sysid.discrepancy.cli`. The flight itself: :mod:`~sysid.discrepancy.data`.

>>> from sysid import discrepancy as D                                   # doctest: +SKIP
>>> res = D.run(D.from_log("flight.tlog", params), params)              # doctest: +SKIP
>>> D.verdict(res)                                                       # doctest: +SKIP

Estimators follow scikit-learn conventions where they are objects (fitted attributes end in ``_``). Batch work
(candidates) goes through ``executor.map`` so any ``concurrent.futures``-style executor (threads, processes,
Dask, Ray) can take it.

Three stages share their name with their main function: after ``import sysid.discrepancy``,
``sysid.discrepancy.replay``, ``.localise`` and ``.candidates`` are the functions; import the modules' other
names from the modules (``from sysid.discrepancy.candidates import Candidate``).
"""

from __future__ import annotations

import importlib
import sys
import types

#: The stages whose public names (their ``__all__``) this package re-exports.
STAGES = ("data", "options", "replay", "statistics", "localise", "terms", "candidates", "fit", "scoring",
          "screen", "excitation", "lookalike", "results", "turbulence", "workflow")


class _Package(types.ModuleType):
    """This package, importing its stages at the first use of a public name (or ``__all__``) rather than at
    ``import``: the ``heli-sitl`` parser imports :mod:`sysid.discrepancy.cli`, and the stages bring numba and
    scipy (start-up time). The stages' names then shadow the submodules of the same name, as
    ``from sysid.discrepancy.<stage> import *`` of each stage, in alphabetical order, would."""

    def __getattribute__(self, name):
        d = super().__getattribute__("__dict__")
        if not d.get("_loaded") and (name == "__all__" or not name.startswith("_")):
            d["_loaded"] = True
            names = set()
            for stage in sorted(STAGES):
                module = importlib.import_module(f"{__name__}.{stage}")
                names.update(module.__all__)
                d.update({n: getattr(module, n) for n in module.__all__})
            d["__all__"] = sorted(names)
        return super().__getattribute__(name)


sys.modules[__name__].__class__ = _Package
