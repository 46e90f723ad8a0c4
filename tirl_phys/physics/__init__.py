"""MuJoCo physics backend: differential-drive AGVs execute grid policies and plans, and every run is audited.

Modules: :mod:`.agv` (robot parameters read from ``assets/agv/agv.xml``), :mod:`.scene` (Scenario ->
MjSpec scene), :mod:`.motion` (ruckig reference profiles), :mod:`.control` (tracking controller),
:mod:`.executor` (closed-loop execution), :mod:`.trace` (the run record), :mod:`.audit` (collision and
grid-equivalence checks), :mod:`.frames` (grid <-> world), :mod:`.gl` (headless GL selection).
"""

from . import gl as _gl

_gl.configure()  # MuJoCo reads MUJOCO_GL when it is first imported: choose the backend before any submodule does
