"""Old import path of :mod:`tirl_phys.policy.policy_file` (self-describing policy files and model cards).

Kept so existing imports keep working.
"""

import sys

from . import policy_file as _module

sys.modules[__name__] = _module  # the same module object: attributes, monkeypatches and isinstance agree
