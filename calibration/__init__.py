"""Calibration of a real rig: camera intrinsics, plate homography, servo mapping, ball colour.

Everything lands in one versioned JSON calibration file, validated on load. Imports only numpy and
OpenCV, so the deploy path can load a calibration on a small board.
"""
