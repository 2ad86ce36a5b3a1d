"""Learned registrators (DeepGMR- and RPM-Net-style, torch); importing this package registers
``deepgmr`` and ``rpmnet`` without importing torch.

Torch lives in :mod:`.models`, :mod:`.checkpoint`, :mod:`.registrator` and :mod:`.training`,
imported only when a registrator is built or a model trained (``pip install 'fusion[learned]'``).
"""

from fusion.registration.learned import config as _config  # noqa: F401
