"""Built-in pipeline stages; importing this package registers them."""

from fusion.stages import align_axes as _align_axes  # noqa: F401
from fusion.stages import synth as _synth  # noqa: F401
from fusion.stages import metrics as _metrics  # noqa: F401
from fusion.stages import report as _report  # noqa: F401
