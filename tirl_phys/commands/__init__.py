"""Subcommands of ``tirl-phys``; every public module here is picked up by :mod:`tirl_phys.cli`."""
