"""The paper's three toggles, ``decouple``, ``sgm`` and ``spt``, as pure config transforms.

Each toggle removes one contribution; the ablation table's rows compose them:
``none = [spt, sgm, decouple]``, ``+decouple = [spt, sgm]``, ``+SGM = [spt]``, full = ``[]``.
"""

from __future__ import annotations

from spatialactor_core.catalog import Catalog
from spatialactor_core.config.base import PipelineConfig
from spatialactor_core.hookspecs import hookimpl
from spatialactor_core.registry import AblationRegistrar


def disable_decouple(cfg: PipelineConfig, catalog: Catalog) -> PipelineConfig:
    """w/o decoupling: the entangled RVT-2-style baseline. RGB, depth and xyz channels go into
    one shared encoder (geometry kind ``entangled``); the semantic encoder keeps only its text
    tower."""
    semantic = cfg.semantic.model_copy(update={"image_features": False})
    return catalog.replace(cfg, semantic=semantic, geometry=catalog.components.parse("geometry", {"kind": "entangled"}))


def disable_sgm(cfg: PipelineConfig, catalog: Catalog) -> PipelineConfig:
    """w/o SGM: no depth expert and no gate; the geometry features come from raw depth alone
    (fusion kind ``raw_only``)."""
    return catalog.replace(cfg, depth_expert=None, fusion=catalog.components.parse("fusion", {"kind": "raw_only"}))


def disable_spt(cfg: PipelineConfig, catalog: Catalog) -> PipelineConfig:
    """w/o SPT's 3D rotary encoding: tokens get a learned 2D grid position embedding instead
    (posenc kind ``learned2d``); the view- and scene-level attention stays."""
    return catalog.replace(cfg, posenc=catalog.components.parse("posenc", {"kind": "learned2d"}))


@hookimpl
def spatialactor_register_ablations(ablations: AblationRegistrar) -> None:
    ablations.add("decouple", disable_decouple, paper="tab:ablation, row 'none' vs '+Decouple'")
    ablations.add("sgm", disable_sgm, paper="tab:ablation, row '+Decouple' vs '+SGM'")
    ablations.add("spt", disable_spt, paper="tab:ablation, row '+SGM' vs '+SPT'")
