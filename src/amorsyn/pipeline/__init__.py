"""The paper's whole pipeline as resumable parts: data, surrogates, encoders, baselines, evaluation.

- :mod:`.reproduction`: :class:`Reproduction`, one reproduce directory (what to train and judge);
- :mod:`.jobs`: the units of work and the process scheduler;
- :mod:`.ensembles`: networks of several seeds and weights trained as one ensemble per method;
- :mod:`.aggregate`: tables over seeds; :mod:`.status`: where every part stands;
- :mod:`.compare`: a report beside another (``reproduce --compare-to``).

Where each file lives is :class:`amorsyn.store.rundir.RunDir`; what each row is, :mod:`amorsyn.pipeline.methods`.
"""

from ..config import Preset
from .reproduction import Reproduction

__all__ = ["Preset", "Reproduction"]
