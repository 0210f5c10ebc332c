"""Reference figures the reports quote beside ours: the source works' published tables.

Values are copied from the seeds (``seeds/README.md`` indexes them) as printed there; a
report shows them under a "for reference" caption, never mixed into our numbers.
"""

from __future__ import annotations

SEED_000_TABLE1 = {
    "YRGBD": [0.7407, 0.7407, 0.7407, 0.7321, 0.7321, 0.7321, 0.7219, 0.6566, 0.3150, 0.00,
              0.6092, 0.4621],
    "YRGB": [0.7168, 0.7088, 0.7088, 0.7088, 0.7002, 0.7002, 0.6792, 0.5571, 0.2319, 0.00,
             0.5712, 0.3671],
    "MRGBD": [0.8855, 0.8855, 0.8855, 0.8855, 0.8642, 0.8258, 0.7772, 0.5255, 0.1365, 0.00,
              0.6671, 0.3598],
    "MRGB": [0.8864, 0.8835, 0.8835, 0.8835, 0.8378, 0.7902, 0.7172, 0.5675, 0.1504, 0.00,
             0.6600, 0.3588],
}
"""Seed 000 Table 1 (mask AP at IoU 0.50…0.95, Mean@0.50, Mean@0.80), quoted for reference."""

SEED_000_TABLE2 = {
    "YRGBD": ["0.8895", "0.0894", "93.62%", "11.62"],
    "YRGB": ["0.8677", "0.1500", "92.63%", "12.04"],
    "MRGBD": ["0.8526", "0.1449", "80.17%", "3.06"],
    "MRGB": ["0.8480", "0.1634", "78.33%", "3.83"],
}
"""Seed 000 Table 2 (mask IoU mean, STD, ratio of continuity, FPS), quoted for reference."""

SEED_000_TABLE3 = {
    "YRGBD": ["3.7941", "5.1552", "0.7357", "0.8860", "93.75%"],
    "YRGB": ["6.3814", "14.7962", "1.9502", "7.1231", "86.25%"],
    "MRGBD": ["7.8367", "15.3753", "1.7870", "5.1424", "83.75%"],
    "MRGB": ["9.2062", "17.6933", "2.1865", "6.5587", "91.25%"],
}
"""Seed 000 Table 3 (position error mean/STD px, angle error mean/STD °) and the text's share
of position errors under 10 px (section 3.3.2), quoted for reference."""

SEED_002_TABLE2 = {
    "Singularized Cutting": [85.8, 93.6, 91.7, 89.1, 94.5, 94.4],
    "Remains": [91.0, 94.0, 96.9, 86.0, 94.1, 91.4],
    "Occluded Cutting": [76.5, 88.5, 86.5, 72.0, 83.2, 86.5],
    "Target Cutting": [78.2, 89.9, 87.1, 86.8, 91.4, 95.0],
    "Average": [82.9, 91.5, 90.6, 83.5, 90.8, 91.8],
}
"""Seed 002 Table 2 (AdaptIS; PQ, SQ, RQ of thing classes ×100, normal then complex
occlusion), quoted for reference."""
