"""The rerun viewer layout a recording opens with."""

from __future__ import annotations

from typing import Any


def default_blueprint() -> Any:
    """Arena view, camera view, time series, serial and event logs."""
    import rerun.blueprint as rrb

    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Vertical(
                rrb.Spatial2DView(name="arena", origin="/", contents=["world/**"]),
                rrb.TextLogView(name="serial", origin="serial/log"),
                row_shares=[3, 1],
            ),
            rrb.Vertical(
                rrb.Spatial2DView(name="camera", origin="camera"),
                rrb.TimeSeriesView(name="wheel speeds", origin="speeds"),
                rrb.TimeSeriesView(name="proximity", origin="sensors/proximity"),
                rrb.TimeSeriesView(name="ambient", origin="sensors/ambient"),
                rrb.Tabs(
                    rrb.TextLogView(name="events", origin="events"),
                    rrb.Spatial2DView(
                        name="EKM map (Figure 4)", origin="ekm/map", contents=["ekm/map/input/**"]
                    ),
                    rrb.Spatial2DView(
                        name="EKM fan-out", origin="ekm/map", contents=["ekm/map/output/**"]
                    ),
                    rrb.TimeSeriesView(name="EKM", origin="ekm", contents=["ekm/winner"]),
                    rrb.TextDocumentView(name="summary", origin="summary"),
                ),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=False,
    )
