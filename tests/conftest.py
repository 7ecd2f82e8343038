import os
import tempfile

# Tests never download anything, draw nothing on screen, and write Drake's cache
# somewhere writable.
os.environ.setdefault("DRAKE_ALLOW_NETWORK", "none")
os.environ.setdefault("MPLBACKEND", "Agg")
os.environ.setdefault("XDG_CACHE_HOME", os.path.join(tempfile.gettempdir(), "drake-aic-cache"))
