"""bmdp_mc.baselines: the methods the main job compares with the BMDP method, each a module defining
``main_job_rows(context, specs)`` (see :mod:`bmdp_mc.methods`)."""

__all__ = ["BASELINES"]

#: The baselines: name (``bmdp-mc run --with-<name>``, a row's ``method``) -> module defining ``main_job_rows``.
BASELINES: dict[str, str] = {"smr": "bmdp_mc.baselines.smr", "imdp": "bmdp_mc.baselines.imdp_sampling"}
