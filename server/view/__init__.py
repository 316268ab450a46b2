"""The live 3-D view and controls in the browser (viser): scene, image panel, controls, plots."""

from server.view.server import ViewError, ViewPortInUse
from server.view.view import LiveView, ViewSettings, create_live_view

__all__ = ["LiveView", "ViewError", "ViewPortInUse", "ViewSettings", "create_live_view"]
