"""MuJoCo physics backend: differential-drive AGVs execute grid policies and plans, and every run is audited.

Modules: :mod:`.agv` (robot parameters read from ``assets/agv/agv.xml``), :mod:`.scene` (Scenario ->
MjSpec scene), :mod:`.motion` (ruckig reference profiles), :mod:`.control` (tracking controller),
:mod:`.executors` (the executors ``lockstep``, ``adg`` and ``orca`` and their one registry; the package's
docstring maps its files), :mod:`.fleet` (the uncertain fleet and its fault kinds), :mod:`.localisation`
(what the controller senses), :mod:`.monitor` (clearance at every physics step), :mod:`.margins` (audit
thresholds and verdicts), :mod:`.trace` (the run record), :mod:`.audit` (collision, margin and
grid-equivalence checks), :mod:`.run` (the one run pipeline), :mod:`.campaign` (Monte-Carlo validation),
:mod:`.orca` (the RVO2 wrapper), :mod:`.gl` (headless GL).  ``executor``, ``adg`` and ``orca_executor``
are the old import paths of the executors (re-exports).
"""

from . import gl as _gl

_gl.configure()  # MuJoCo reads MUJOCO_GL when it is first imported: choose the backend before any submodule does
