"""Classical registrators; importing this package registers them."""

from fusion.registration.classical import cpd as _cpd  # noqa: F401
from fusion.registration.classical import gicp as _gicp  # noqa: F401
from fusion.registration.classical import icp as _icp  # noqa: F401
from fusion.registration.classical import ransac as _ransac  # noqa: F401
from fusion.registration.classical import upright as _upright  # noqa: F401
