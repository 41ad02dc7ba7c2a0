"""pytest: the torch modules of this package are not collected where torch is absent."""

import importlib.util

collect_ignore = [] if importlib.util.find_spec("torch") else ["network.py"]
