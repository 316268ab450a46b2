"""Write marker.png: an ArUco-like, non-periodic black-and-white marker for template matching."""

from pathlib import Path

import cv2
import numpy as np

CELL_PX = 40
"""Side of one grid cell in the texture [px]."""

# 6x6 cells: a black border ring around a 4x4 bit field (1 = black). The bits are
# chosen with no rotational or mirror symmetry and no repeating row or column, so
# a 32x32 correlation template cut around the centre has one clear peak.
BITS = np.array(
    [
        [1, 0, 1, 1],
        [0, 0, 1, 0],
        [1, 1, 0, 0],
        [0, 1, 0, 1],
    ],
    dtype=np.uint8,
)


def make_marker() -> np.ndarray:
    """Build the marker image.

    Returns:
        Grayscale image, shape (6 * CELL_PX, 6 * CELL_PX), uint8, 0 = black, 255 = white.
    """
    cells = np.ones((6, 6), dtype=np.uint8)
    cells[1:5, 1:5] = BITS
    image = np.where(cells == 1, 0, 255).astype(np.uint8)
    return np.kron(image, np.ones((CELL_PX, CELL_PX), dtype=np.uint8))


def main() -> None:
    """Write marker.png next to this script."""
    out = Path(__file__).resolve().parent / "marker.png"
    cv2.imwrite(str(out), make_marker())
    print(f"wrote {out.name}")


if __name__ == "__main__":
    main()
