"""Built-in pipeline stages; importing this package registers them."""

from fusion.stages import align_axes as _align_axes  # noqa: F401
from fusion.stages import clip as _clip  # noqa: F401
from fusion.stages import dense as _dense  # noqa: F401
from fusion.stages import frames as _frames  # noqa: F401
from fusion.stages import fuse as _fuse  # noqa: F401
from fusion.stages import metrics as _metrics  # noqa: F401
from fusion.stages import register as _register  # noqa: F401
from fusion.stages import report as _report  # noqa: F401
from fusion.stages import sfm as _sfm  # noqa: F401
from fusion.stages import synth as _synth  # noqa: F401
