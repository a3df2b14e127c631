"""``python -m shonan_bench``."""

from . import main

main()
