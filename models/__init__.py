"""Bundled data: ``warehouse.json`` ships in the wheel as package data of ``bmdp_mc.models``."""
