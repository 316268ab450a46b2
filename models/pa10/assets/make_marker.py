"""Write marker.png: ArUco marker 14 of OpenCV's DICT_4X4_50, 6 x 6 cells of 40 px."""

from pathlib import Path

import cv2
import numpy as np

CELL_PX = 40
"""Side of one grid cell in the texture [px]."""

DICTIONARY = cv2.aruco.DICT_4X4_50
"""The ArUco dictionary: 4 x 4 data bits inside a one-cell black border (6 x 6 cells)."""

MARKER_ID = 14
"""Id of the marker in `DICTIONARY`.

Chosen among the dictionary's 50 markers for the template tracker: in the hand
image at `home`, the 32x32 correlation template cut around the marker centre
has the lowest second peak (0.44, 8 px or more from the true match) of all 50.
"""


def make_marker() -> np.ndarray:
    """Build the marker image.

    Returns:
        Grayscale image, shape (6 * CELL_PX, 6 * CELL_PX), uint8, 0 = black, 255 = white.
    """
    dictionary = cv2.aruco.getPredefinedDictionary(DICTIONARY)
    return cv2.aruco.generateImageMarker(dictionary, MARKER_ID, 6 * CELL_PX, borderBits=1)


def main() -> None:
    """Write marker.png next to this script."""
    out = Path(__file__).resolve().parent / "marker.png"
    cv2.imwrite(str(out), make_marker())
    print(f"wrote {out.name}")


if __name__ == "__main__":
    main()
