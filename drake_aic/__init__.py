"""drake-aic: the active inference controller of Baioumy et al. (ICRA 2021) as Drake systems."""
