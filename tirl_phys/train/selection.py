"""Old import path of :mod:`tirl_phys.train.model_selection` (model and temperature selection order).

Kept so existing imports keep working.
"""

import sys

from . import model_selection as _module

sys.modules[__name__] = _module  # the same module object: attributes, monkeypatches and isinstance agree
