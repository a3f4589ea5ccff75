"""Synthetic camera view for the SITL: what the drone's camera sees with its pose and lens.

Pure: ``render_frame`` takes the camera model, the camera pose (optical-to-NED rotation
and NED position, see :mod:`cinepilot.core.geometry`), the lens state and the scene, and
returns a :class:`PIL.Image.Image`. The only I/O is the explicit :func:`save_png`.

How depth of field is made visible: every element is blurred by its own thin-lens circle
of confusion (:func:`cinepilot.core.optics.blur_diameter_px`).

- The background (sky, and the ground plane ``down = 0`` with a 1 m grid) is shaded per
  pixel with numpy. Its depth varies per pixel, so it is blurred with a small pyramid of
  Gaussian blurs and each pixel blends the two levels around its own blur radius.
- Solid elements (parts of people and props) are depth-sorted, grouped into layers of
  similar blur, rasterised per layer with ``ImageDraw`` from projected, near-clipped
  geometry, blurred in premultiplied alpha (so edges fade instead of darkening) and
  composited back to front.

A disk of radius R and a Gaussian of sigma R/2 have the same second moment, so a blur
circle of diameter b is rendered as a Gaussian of sigma b/4 (radius capped at
:data:`MAX_BLUR_RADIUS_PX` full-resolution pixels, skipped below
:data:`MIN_BLUR_RADIUS_PX`). Limits, stated so nobody is surprised: one blur per element
part (a long wall is split in 2 m pieces for that reason), no occlusion of solids by the
ground, hard-edged polygons only for in-focus layers (those are supersampled 2x).

Modules: :mod:`~sitl.renderer.model` (inputs and their checks),
:mod:`~sitl.renderer.geometry` (projection, figures and props as shaded shapes),
:mod:`~sitl.renderer.raster` (background, blur, layers), :mod:`~sitl.renderer.annotate`
(overlays, legend, contact sheets, PNG), :mod:`~sitl.renderer.frame` (``render_frame``).
"""

from sitl.renderer.annotate import contact_sheet as contact_sheet
from sitl.renderer.annotate import save_png as save_png
from sitl.renderer.annotate import side_by_side as side_by_side
from sitl.renderer.frame import render_frame as render_frame
from sitl.renderer.model import HEAD_CENTRE_FRACTION as HEAD_CENTRE_FRACTION
from sitl.renderer.model import HEAD_RADIUS_FRACTION as HEAD_RADIUS_FRACTION
from sitl.renderer.model import LEG_TOP_FRACTION as LEG_TOP_FRACTION
from sitl.renderer.model import MAX_BLUR_RADIUS_PX as MAX_BLUR_RADIUS_PX
from sitl.renderer.model import MIN_BLUR_RADIUS_PX as MIN_BLUR_RADIUS_PX
from sitl.renderer.model import NEAR_CLIP_M as NEAR_CLIP_M
from sitl.renderer.model import PERSON_PALETTE_RGB as PERSON_PALETTE_RGB
from sitl.renderer.model import PROP_KINDS as PROP_KINDS
from sitl.renderer.model import RGB as RGB
from sitl.renderer.model import SKIN_RGB as SKIN_RGB
from sitl.renderer.model import SKY_DEPTH_M as SKY_DEPTH_M
from sitl.renderer.model import TORSO_BOTTOM_FRACTION as TORSO_BOTTOM_FRACTION
from sitl.renderer.model import TORSO_TOP_FRACTION as TORSO_TOP_FRACTION
from sitl.renderer.model import TORSO_WIDTH_FRACTION as TORSO_WIDTH_FRACTION
from sitl.renderer.model import TROUSERS_RGB as TROUSERS_RGB
from sitl.renderer.model import TRUNK_RGB as TRUNK_RGB
from sitl.renderer.model import Figure as Figure
from sitl.renderer.model import FigureLike as FigureLike
from sitl.renderer.model import Overlay as Overlay
from sitl.renderer.model import Prop as Prop
from sitl.renderer.model import PropLike as PropLike
from sitl.renderer.model import RenderError as RenderError
