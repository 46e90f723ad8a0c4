"""Packaging beyond pyproject.toml: the top-level data folders travel inside the wheel.

``assets/`` (the AGV's MJCF), ``policies/`` (trained checkpoints, model cards, curves, reports) and
``trajectories/`` (the real3 scenario and reference run) stay top-level folders in the repository; the
wheel maps each into the package as ``tirl_phys/_shipped/<folder>`` (every subfolder a data-only
package), where :mod:`tirl_phys.resources` finds them.  Everything else is in pyproject.toml.
"""

from pathlib import Path

from setuptools import find_packages, setup

ROOT = Path(__file__).resolve().parent
DATA_FOLDERS = ("assets", "policies", "trajectories")
SHIPPED = "tirl_phys._shipped"

packages = find_packages(include=["tirl_phys", "tirl_phys.*"])
package_dir = {}
# data-only folders inside the package are packages of their own (setuptools would otherwise warn)
packages += ["tirl_phys.benchmarks.data", "tirl_phys.train.configs", "tirl_phys.vda5050.schemas"]
package_data = {
    "tirl_phys.benchmarks.data": ["*.npz", "*.json", "*.md"],
    "tirl_phys.evaluate": ["*.json"],
    "tirl_phys.train.configs": ["*.json"],
    "tirl_phys.vda5050.schemas": ["*/*.schema", "LICENSE.txt"],  # VDA 5050 JSON schemas + their licence
}
for folder in DATA_FOLDERS:
    for d in sorted(p for p in [ROOT / folder, *(ROOT / folder).rglob("*")] if p.is_dir()):
        if d.name == "__pycache__":
            continue
        rel = d.relative_to(ROOT)
        dotted = next((k for k, part in enumerate(rel.parts) if "." in part), None)
        if dotted is not None:
            # a folder name with a dot (LoRR's `random.domain/`) cannot be a package: its files travel as data of
            # the nearest package above it (created first: parents sort before their children)
            above = ".".join((SHIPPED, *rel.parts[:dotted]))
            package_data[above].append("/".join((*rel.parts[dotted:], "*")))
            continue
        name = ".".join((SHIPPED, *rel.parts))
        packages.append(name)
        package_dir[name] = str(rel)
        package_data[name] = ["*"]

setup(packages=packages, package_dir=package_dir, package_data=package_data)
