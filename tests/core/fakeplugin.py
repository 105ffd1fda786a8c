"""Builders for throwaway plugin distributions on disk, found through real entry points."""

from __future__ import annotations

import textwrap
from pathlib import Path

GOOD_PLUGIN = '''
from typing import Literal

from torch import nn

from spatialactor_core.config.base import FusionConfig
from spatialactor_core.hookspecs import hookimpl
from spatialactor_core.interfaces.fusion import FusionGate


class EchoFusionConfig(FusionConfig):
    kind: Literal["echo_fusion"] = "echo_fusion"


class EchoFusion(FusionGate):
    def __init__(self, specs):
        super().__init__()
        self._specs = dict(specs)

    @property
    def feature_specs(self):
        return self._specs

    def forward(self, geometry, expert):
        return dict(geometry)


def build(cfg, ctx):
    return EchoFusion(ctx.specs["geometry"])


@hookimpl
def spatialactor_register_components(registry):
    registry.add(EchoFusionConfig, build=build, tiny=EchoFusionConfig)


def keep_everything(cfg, catalog):
    """Removes nothing (a toggle from a third-party plugin)."""
    return cfg


@hookimpl
def spatialactor_register_ablations(ablations):
    ablations.add("nothing", keep_everything, paper="none")
'''


def echo_variant(kind: str, build_body: str = "return EchoFusion(ctx.specs['geometry'])") -> str:
    """:data:`GOOD_PLUGIN` with another kind name and builder body, and without its toggle."""
    source = GOOD_PLUGIN.replace("echo_fusion", kind).replace("return EchoFusion(ctx.specs[\"geometry\"])", build_body)
    return source.split("\n\ndef keep_everything")[0] + "\n"


def make_distribution(root: Path, dist: str, module: str, source: str, *, ep_name: str | None = None) -> Path:
    """Write ``module.py`` and ``<dist>-0.1.dist-info`` with a ``spatialactor`` entry point into ``root``."""
    root.mkdir(parents=True, exist_ok=True)
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{dist.replace('-', '_')}-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 0.1\n")
    (info / "top_level.txt").write_text(f"{module}\n")  # importlib.metadata.packages_distributions reads it
    (info / "entry_points.txt").write_text(f"[spatialactor]\n{ep_name or module} = {module}\n")
    return root
