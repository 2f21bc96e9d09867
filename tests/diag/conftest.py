"""tests/diag: the TCU's UDS server, fault memory, NVM and the tester."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
