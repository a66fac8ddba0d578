import sys
from pathlib import Path

# Lets tests import helpers.py without making tests/ a package.
sys.path.insert(0, str(Path(__file__).parent))
