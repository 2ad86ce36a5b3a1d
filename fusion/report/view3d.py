"""The interactive 3D view of the report: a plotly WebGL scatter with plotly.js embedded."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def scatter3d_html(
    xyz: NDArray[np.float64], rgb: NDArray[np.uint8] | None, *, title: str, div_id: str = "view3d"
) -> str:
    """An HTML fragment (a div plus plotly.js inline) showing (n, 3) points in 3D.

    The plotly library is embedded, so the page works offline with no external requests.
    """
    import plotly.graph_objects as go

    centre = xyz.mean(axis=0) if len(xyz) else np.zeros(3)
    # float32 about the centre keeps 0.1 mm over kilometres and halves the embedded data.
    p = (xyz - centre).astype(np.float32)
    if rgb is not None:
        colour: object = [f"rgb({r},{g},{b})" for r, g, b in rgb]
        marker = {"size": 1.5, "color": colour}
    else:
        marker = {"size": 1.5, "color": p[:, 2], "colorscale": "Viridis"}
    fig = go.Figure(
        go.Scatter3d(
            x=p[:, 0], y=p[:, 1], z=p[:, 2], mode="markers", marker=marker, hoverinfo="skip"
        )
    )
    fig.update_layout(
        title=title,
        height=640,
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
        scene={"aspectmode": "data", "xaxis_title": "x", "yaxis_title": "y", "zaxis_title": "z"},
    )
    return str(
        fig.to_html(
            full_html=False, include_plotlyjs=True, div_id=div_id, config={"displaylogo": False}
        )
    )
