"""Visual outputs of physics runs: rerun recordings (:mod:`.rerun_log`, the only module that imports rerun)
and the shared robot colour palette (:mod:`.palette`).  Videos are rendered by :mod:`tirl_phys.physics.render`.
"""
