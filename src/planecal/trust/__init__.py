"""Trust: is a calibration determined by its measurements, and does the model explain them?

One module per concern:

- :mod:`~planecal.trust.metric`: millimetres of mapped points, the unit of every judgement;
- :mod:`~planecal.trust.directions`: the calibration's independent directions, in words;
- :mod:`~planecal.trust.conditions`: the paper's section 4.3 degenerate configurations and
  the motion advice;
- :mod:`~planecal.trust.observability`: which directions are determined; the refusal;
- :mod:`~planecal.trust.fit`: the goodness-of-fit test;
- :mod:`~planecal.trust.uncertainty`: the delete-one-frame jackknife;
- :mod:`~planecal.trust.assess`: all of the above on one refined calibration;
- :mod:`~planecal.trust.competing`: whether a competing surface is information or a warning;
- :mod:`~planecal.trust.declared`: the numbers typed into dataset.yaml behind the planes;
- :mod:`~planecal.trust.sensitivity`: how far each of them moves the calibration;
- :mod:`~planecal.trust.consistency`: what the data say about the declared planes;
- :mod:`~planecal.trust.declared_checks`: both, with their warnings;
- :mod:`~planecal.trust.verdict`: plausibility checks, ``confident`` and ``consistent``;
- :mod:`~planecal.trust.report`: the Markdown report section;
- :mod:`~planecal.trust.options`: :class:`DiagnosticsOptions` (config section ``diagnostics``).

``planecal.estimation`` (its ``procedure``) imports this package's modules, which import
``planecal.estimation``'s: it is imported first here, so that ``import planecal.trust`` works
before ``planecal.estimation`` is imported (it failed on the circle).
"""

import planecal.estimation  # noqa: F401, I001  (first; see above)
from planecal.trust.assess import assess
from planecal.trust.options import DiagnosticsOptions
from planecal.trust.report import diagnostics_markdown
from planecal.trust.uncertainty import jackknife
from planecal.trust.verdict import verdict

__all__ = ["DiagnosticsOptions", "assess", "diagnostics_markdown", "jackknife", "verdict"]
