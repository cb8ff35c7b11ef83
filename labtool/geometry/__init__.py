"""Pure projective geometry: no I/O, no devices, no UI.

Call as ``from labtool import geometry as g; g.fit_conic(points)``.
"""

from .conic_pencil import (
    ConcentricSolution,
    ConicIntersection,
    concentric_centre,
    conic_normaliser,
    intersect_conics,
    intersect_conics_quartic,
    split_degenerate_conic,
)
from .conics import (
    conic_from_coefficients,
    conic_from_ellipse,
    ellipse_centre,
    ellipse_parameters,
    fit_conic,
    fit_ellipse,
    intersect_line_conic,
    is_ellipse,
    normalise_conic,
    sample_ellipse,
    sampson_distance,
    transform_conic,
)
from .homogeneous import from_homogeneous, hartley_normalisation, to_homogeneous, unit
from .homography import apply_homography, homography_dlt
from .iac import (
    IACSolution,
    K_from_iac,
    K_from_iac_closed_form,
    circular_point_rows,
    iac_from_K,
    solve_iac,
    theta_to_matrix,
    v_row,
)
from .lines import fit_line, intersect_lines, line_through, normalise_line, point_line_distance
from .rotations import (
    R_from_rvec,
    angle_between_rotations,
    look_at,
    nearest_rotation,
    rotation_about,
    rvec_from_R,
)
from .vanishing import vanishing_line, vanishing_point

__all__ = [
    "ConcentricSolution",
    "ConicIntersection",
    "IACSolution",
    "K_from_iac",
    "K_from_iac_closed_form",
    "R_from_rvec",
    "angle_between_rotations",
    "apply_homography",
    "circular_point_rows",
    "concentric_centre",
    "conic_from_coefficients",
    "conic_from_ellipse",
    "conic_normaliser",
    "ellipse_centre",
    "ellipse_parameters",
    "fit_conic",
    "fit_ellipse",
    "fit_line",
    "from_homogeneous",
    "hartley_normalisation",
    "homography_dlt",
    "iac_from_K",
    "intersect_conics",
    "intersect_conics_quartic",
    "intersect_line_conic",
    "intersect_lines",
    "is_ellipse",
    "line_through",
    "look_at",
    "nearest_rotation",
    "normalise_conic",
    "normalise_line",
    "point_line_distance",
    "rotation_about",
    "rvec_from_R",
    "sample_ellipse",
    "sampson_distance",
    "solve_iac",
    "split_degenerate_conic",
    "theta_to_matrix",
    "to_homogeneous",
    "transform_conic",
    "unit",
    "v_row",
    "vanishing_line",
    "vanishing_point",
]
