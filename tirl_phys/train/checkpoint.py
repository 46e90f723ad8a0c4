"""Old import path of :mod:`tirl_phys.train.training_state` (training-state files of a run).

Kept so existing imports keep working.
"""

import sys

from . import training_state as _module

sys.modules[__name__] = _module  # the same module object: attributes, monkeypatches and isinstance agree
