"""Old import path of :mod:`tirl_phys.policy.action_selection` (greedy / softmax action selection).

Kept so existing imports keep working.
"""

import sys

from . import action_selection as _module

sys.modules[__name__] = _module  # the same module object: attributes, monkeypatches and isinstance agree
