"""Files: the CSV/NPZ export (``export``), the paper's figures (``figures``) and Rerun
recordings (``rrd``, the only package that imports rerun)."""
