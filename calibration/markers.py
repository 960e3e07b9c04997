"""Images for the plate step: the printable ArUco sheet and clicked corners.

- :func:`aruco_sheet`: the printable plate template with the corner markers of an
  :class:`~ballplate.calibration.plate.ArucoLayout` (``ballplate-calibrate markers``).
- :func:`click_corners`: the four plate corners clicked by a person in an OpenCV window
  (``ballplate-calibrate plate --click``).

Each returns its image or points; the command writes and prints. A rendered frame of a rig (to
run the plate and colour steps without one) is the simulated room's:
``ballplate.simulated.frames.synthetic_frame`` and ``ballplate-render``.
"""

from __future__ import annotations

import logging

import cv2
import numpy as np

from ballplate.calibration.errors import CalibrationError
from ballplate.calibration.plate import ArucoLayout

__all__ = ["CORNER_ORDER", "aruco_sheet", "click_corners"]

logger = logging.getLogger(__name__)

CORNER_ORDER = "+x+y, -x+y, -x-y, +x-y"
"""The order in which the plate corners are given or clicked."""


def aruco_sheet(layout: ArucoLayout, plate_half_size_m: float, dpi: int) -> np.ndarray:
    """The plate template at true size: white, the markers of ``layout``, a grey outline.

    A square ``uint8`` grey image of side ``2 · plate_half_size_m`` at ``dpi`` dots per inch;
    plate +x is to the right and +y up on the printed sheet.
    """
    px_per_m = dpi / 0.0254
    side = int(round(2 * plate_half_size_m * px_per_m))
    sheet = np.full((side, side), 255, np.uint8)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, layout.dictionary))
    for m in layout.markers:
        n = int(round(m.size_m * px_per_m))
        image = cv2.aruco.generateImageMarker(dictionary, m.marker_id, n, borderBits=1)
        # Image rows run down, plate +y runs up.
        x0 = int(round((m.center_m[0] + plate_half_size_m) * px_per_m - n / 2))
        y0 = int(round((plate_half_size_m - m.center_m[1]) * px_per_m - n / 2))
        sheet[y0:y0 + n, x0:x0 + n] = image
    cv2.rectangle(sheet, (0, 0), (side - 1, side - 1), 160, 1)
    logger.debug("ArUco sheet %dx%d px, %d markers", side, side, len(layout.markers))
    return sheet


def click_corners(image: np.ndarray) -> list[list[float]]:
    """The four plate corners, in :data:`CORNER_ORDER`, clicked in a window showing ``image``.

    Raises:
        CalibrationError: OpenCV has no GUI (a headless build), or the person pressed Esc.
    """
    clicks: list[list[float]] = []
    title = f"click the plate corners: {CORNER_ORDER} (Esc cancels)"
    try:
        cv2.namedWindow(title)
    except cv2.error as exc:
        raise CalibrationError("this OpenCV build has no GUI (opencv-python-headless): give the "
                               "corners with --corners x,y x,y x,y x,y instead of --click") \
            from exc

    def on_mouse(event: int, x: int, y: int, *_: object) -> None:
        if event == cv2.EVENT_LBUTTONDOWN:
            clicks.append([float(x), float(y)])

    cv2.setMouseCallback(title, on_mouse)
    while len(clicks) < 4:
        shown = image.copy()
        for x, y in clicks:
            cv2.circle(shown, (int(x), int(y)), 5, (0, 0, 255), 2)
        cv2.imshow(title, shown)
        if cv2.waitKey(30) == 27:
            cv2.destroyWindow(title)
            raise CalibrationError("corner clicking cancelled")
    cv2.destroyWindow(title)
    return clicks
