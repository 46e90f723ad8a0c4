"""Old import path of :mod:`tirl_phys.judge`, the plan judge (``from tirl_phys.validate import validate``).

The README documents ``tirl_phys.validate.validate``: this is the same module object as
:mod:`tirl_phys.judge`, so attributes, monkeypatches and isinstance checks agree.
"""

import sys

from . import judge as _module

sys.modules[__name__] = _module
