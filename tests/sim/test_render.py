"""The PNG caption: a line that would run past the image's edge is drawn smaller, a short one as it was."""
import cv2
import numpy as np

from sim.render import caption_line

LONG = "student tadpo-mu0.25-vnorm-worlds-demos-rbc-long-anneal_s0: goal, cp 0.95, 180 steps"


def _right_edge(img: np.ndarray) -> int:
    return int(np.nonzero(img.any(axis=(0, 2)))[0].max())


def test_a_long_caption_line_is_shrunk_to_fit_inside_the_image():
    assert cv2.getTextSize(LONG, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)[0][0] > 640 - 16  # too wide at the usual size
    img = np.zeros((44, 640, 3), np.uint8)
    caption_line(img, LONG, 37)
    assert 580 < _right_edge(img) < 640 - 4  # fills the line, inside the margin


def test_a_short_caption_line_keeps_its_size():
    short = "slopes-test-003: goal"
    img = np.zeros((44, 640, 3), np.uint8)
    caption_line(img, short, 37)
    width = cv2.getTextSize(short, cv2.FONT_HERSHEY_SIMPLEX, 0.5, 1)[0][0]
    assert abs(_right_edge(img) - (8 + width)) <= 4  # anti-aliasing
