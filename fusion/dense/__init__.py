"""Dense reconstruction: multi-view stereo depth maps from an SfM model, fused into one cloud.

``run_dense(sfm_dir, out_dir, options)`` is what the ``dense`` stage and ``fusion dense`` call.
"""

from fusion.dense.options import DenseOptions
from fusion.dense.run import DenseResult, run_dense

__all__ = ["DenseOptions", "DenseResult", "run_dense"]
