"""Dam break against an obstacle: the column of cases/dam_break.py, a box on the floor.

The box (0.2 L wide, 0.4 L high, from x = 2.4 L) stands in the surge's path: the
surge hits it, overtops it and reaches the far wall.  Writes what
``cases/dam_break.py`` writes (the front against Koshizuka & Oka until it nears the
obstacle) and the force of the fluid on the obstacle each step (``forces.csv``,
``forces.png``), the box's surface (``solids/obstacle.vtp``) beside the frames, and
in ``summary.json`` the most fluid particles ever inside the obstacle (0) and the
peak horizontal force.
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dam_break import main as _main


def main(argv: list[str] | None = None) -> dict:
    return _main(argv, obstacle=True)


if __name__ == "__main__":
    main(sys.argv[1:])
