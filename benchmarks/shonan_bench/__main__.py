"""``python -m shonan_gtsam.bench``."""
from . import main

main()
