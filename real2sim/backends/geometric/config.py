"""Settings of the geometric backend: one frozen dataclass per stage or rule, every threshold
named with its unit. ``GeometricConfig`` nests them; each validates itself on construction and
raises :class:`~real2sim.errors.InputError` saying what it expected and what it found.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field, fields

from real2sim.errors import InputError


def _validate(cfg, positive=(), shares=(), angles=(), integers=(), skip=()) -> None:
    """Raise InputError for the first field of ``cfg`` that is not a number >= 0: > 0 where in
    ``positive``, in [0, 1] in ``shares``, in [0, 90] (degrees) in ``angles``, an integer in
    ``integers``; fields in ``skip`` are not checked."""
    for f in fields(cfg):
        if f.name in skip:
            continue
        v = getattr(cfg, f.name)
        kind = numbers.Integral if f.name in integers else numbers.Real
        if f.name in positive:
            ok, expected = (lambda x: x > 0), "> 0"
        elif f.name in shares:
            ok, expected = (lambda x: 0 <= x <= 1), "in [0, 1] (a share)"
        elif f.name in angles:
            ok, expected = (lambda x: 0 <= x <= 90), "in [0, 90] (degrees)"
        else:
            ok, expected = (lambda x: x >= 0), ">= 0"
        if not (isinstance(v, kind) and not isinstance(v, bool) and bool(ok(v))):
            what = "an integer" if f.name in integers else "a number"
            raise InputError(f"{type(cfg).__name__}.{f.name} = {v!r}: expected {what} {expected}.")


@dataclass(frozen=True)
class EnvironmentConfig:
    """Plane detection, slab construction and the pixels the environment explains.

    Attributes:
        plane_threshold: RANSAC inlier distance [m].
        min_plane_fraction: a plane must explain this share of the points in B ...
        min_plane_points: ... and at least this many points at 640x480 (scaled by the image's
            pixel count: a 320x240 view sees a quarter of the points on the same board).
        min_extent: its patch must span this much along its short side [m] ...
        min_length: ... and this much along its long side (object faces are smaller; tables,
            boards and walls larger) ...
        min_length_wall: ... or this much for walls (walls are seen in bands between boards).
        min_fill: ... and cover at least this share of its bounding rectangle (a real surface is
            seen nearly everywhere around the clutter; object tops at a common height are not).
        min_fill_wall: the same for walls, which clutter in front of them hides far more.
        piece_share: the pieces of a surface seen between occluders join its patch when they
            hold at least this share of its largest piece's raster cells (and 10 cells) ...
        piece_share_wall: ... or this share for walls: the boards in front of a shelf's back
            panel cut it into one band per compartment, and the top compartment's band, seen
            between its objects, is a small one (a piece left out became a free body with the
            side panel it touches).
        horizontal_cos: |n_z| above this counts as horizontal (the world frame is gravity-aligned).
        vertical_sin: |n_z| below this counts as vertical (walls).
        min_separation: a new plane parallel to an accepted one (|n1 . n2| above
            ``parallel_cos``) must lie at least this far from it [m] (shelf boards and walls are
            farther apart; closer "planes" are the sensor-noise band of the first one plus
            object bases).
        parallel_cos: planes whose normals' |dot product| exceeds this are parallel (~10 degrees).
        height_band: a horizontal hypothesis is fitted to the points within this of its height
            histogram peak [m].
        max_wall_failures: wall hypotheses stop after this many rejected ones.
        max_seen_through: a slab rectangle may overlap observed free space by at most this share.
        trim_seen_through: a wall rectangle's side moves in, ``cell`` / 2 at a time, while more
            than this share of its outermost strip is observed free space (the camera saw past
            it: the strip is not wall), and then by ``slab_margin`` more, so that its slab ends
            where the free space begins (a cabinet front seen by a low camera together with the
            side walls' front edges otherwise rises above the board it holds, a lip that is not
            there).
        slab_margin: slabs extend this far beyond their patch rectangle [m].
        max_planes: stop after this many planes.
        min_edge_points: points a height band needs to be tried as a board seen edge-on.
        support_thickness: slab thickness under horizontal surfaces [m].
        wall_thickness: slab thickness behind vertical surfaces [m].
        cell: raster cell for the connected-patch analysis [m].
        seed: RANSAC seed.
        surface_clearance: points within this height above a support (or in front of a wall)
            belong to that surface, not to an object [m]; also the clearance of the support
            search under a segment (``support.support_below``).
        free_space_margin: a point is seen through when the observed depth at its pixel lies
            this much beyond it [m] (plane detection's free-space test).
        residual_band: points within this distance of a support's plane are measured against
            its fitted quadratic surface instead (``planes.surface_residual``) [m].
        lowest_margin: the lowest support explains the pixels within this margin of its patch
            (the table continues behind the clutter, to its edge) [m] ...
        patch_margin: ... every other plane within this margin of its patch rectangle [m].
        raised_floor_min, raised_floor_max: a floor this far above a support [m] (a bin's or
            tray's on a table; ``planes._raised_floors``) is a support of its own when ...
        rim_height, rim_band, rim_points: ... at least two sides of its rectangle have a rim:
            ``rim_points`` points within ``rim_band`` [m] of the side rising ``rim_height``
            [m] or more above the floor (``raised_floor_max`` 0 turns the rule off) ...
        floor_flat_band, floor_flat_share: ... and this share of its points lie within this
            band [m] of its height (a surface, not a band of the objects' walls).
    """

    plane_threshold: float = 0.008
    min_plane_fraction: float = 0.015
    min_plane_points: int = 1500
    min_extent: float = 0.12
    min_length: float = 0.3
    min_length_wall: float = 0.4
    min_fill: float = 0.4
    min_fill_wall: float = 0.12
    piece_share: float = 0.1
    piece_share_wall: float = 0.05
    horizontal_cos: float = 0.998
    min_separation: float = 0.1
    max_seen_through: float = 0.15
    trim_seen_through: float = 0.5
    slab_margin: float = 0.01
    vertical_sin: float = 0.1
    max_planes: int = 8
    min_edge_points: int = 300
    support_thickness: float = 0.04
    wall_thickness: float = 0.02
    cell: float = 0.02
    seed: int = 0
    surface_clearance: float = 0.008
    free_space_margin: float = 0.02
    residual_band: float = 0.05
    raised_floor_min: float = 0.008
    raised_floor_max: float = 0.03
    rim_height: float = 0.03
    rim_band: float = 0.03
    rim_points: int = 30
    floor_flat_band: float = 0.003
    floor_flat_share: float = 0.7
    lowest_margin: float = 0.1
    patch_margin: float = 0.02
    parallel_cos: float = 0.985
    height_band: float = 0.015
    max_wall_failures: int = 4

    def __post_init__(self):
        _validate(
            self,
            positive=("plane_threshold", "support_thickness", "wall_thickness", "cell"),
            shares=(
                "min_plane_fraction",
                "min_fill",
                "min_fill_wall",
                "piece_share",
                "piece_share_wall",
                "horizontal_cos",
                "max_seen_through",
                "trim_seen_through",
                "vertical_sin",
                "parallel_cos",
                "floor_flat_share",
            ),
            integers=("min_plane_points", "max_planes", "min_edge_points", "max_wall_failures"),
            skip=("seed",),
        )


@dataclass(frozen=True)
class SegmentationConfig:
    """Attributes:
    depth_jump_rel: neighbours split when |dz| > depth_jump_abs + depth_jump_rel * z.
    depth_jump_abs: [m].
    color_split: Lab distance above which a neighbour pair with some depth change
        (> 1/3 of the jump threshold) is split.
    flying_rel: a pixel is a flying pixel when it differs from its 5x5 median depth by more
        than flying_abs + flying_rel * z (``visibility.flying_pixels``; flying pixels are
        left out of plane detection and segmentation alike).
    flying_abs: [m].
    min_pixels: smaller components are dropped.
    min_size: components whose 3D extent is below this [m] are dropped.
    merge_distance: fragments closer than this in 3D [m] ...
    merge_color: ... with median Lab colours closer than this are merged (lightness weighted
        by ``merge_lightness``) ...
    merge_chroma: ... or with mean chromaticities (rgb / (r + g + b)) closer than this (0: off)
        ...
    merge_shading: ... at intensities within this factor: diffuse shading scales a surface's
        intensity, not its chromaticity.
    crease: concavity (normal change per unit length along the surface, dimensionless
        sin-like measure) above which a pixel lies in a concave crease; creases are where
        touching objects meet, so they separate instances and are re-attached afterwards
        to the nearest instance (0 turns the cue off).
    crease_step: pixel baseline for normals and concavity.
    reattach_distance: crease pixels within this 3D distance of an instance join it [m].
    color_edge: Lab distance between the pixels ``color_step`` before and after a pixel (in x or
        y, after a Gaussian blur of ``color_blur`` pixels, lightness weighted by
        ``color_lightness``) above which the pixel lies on a colour edge; colour edges separate
        instances at any depth like creases and are re-attached the same way (0: off) ...
    color_edge_low: ... and pixels above this joined to such a pixel (hysteresis).
    color_step: [pixels].
    diagonal: join diagonal neighbours too (8-connected pixel graph); off, one-pixel colour
        edges and creases separate what they bound (4-connected).
    convex_fold: a colour change along an image axis on which the surface bends away from the
        camera by more than this (the crease measure's sign reversed) is an object's own shaded
        edge and separates nothing (0: off).
    enclosed: a segment whose boundary is at least this share smooth, depth-continuous contact
        with one larger neighbour is a piece of it and merges (``merge_enclosed``; 1: off).
    enclosed_rounds: merge rounds at most.
    cavity: a segment whose boundary is at least this share contact of any kind (creases and
        depth jumps included) with one larger neighbour, below its rim and over its footprint,
        is the inside of that open container and merges (``merge_enclosed``; 1: off).
    color_blur: Gaussian sigma [pixels] (0: none).
    color_lightness: weight of L against a, b (shading changes lightness, not hue).
    seam_share: two segments whose depth-continuous seam is at least this share of the smaller
        one's boundary ... (``seg_seams.merge_smooth_seams``; 1: off)
    seam_min_pixels: ... and at least this many pixel pairs long ...
    seam_convex: ... where the surface bends away from the camera (the crease measure's sign
        reversed, over ``seam_step`` pixels, median along the seam) by at least this (one
        curved surface: a bottle's label edge, a bowl's side) and by ``seam_convex_fine`` over
        ``crease_step`` pixels (two flat faces seen small meet in a convex edge that spreads
        along the whole seam over ``seam_step`` pixels) ...
    seam_concave: ... and folds towards it (median) by less than this (touching objects meet
        in a concave valley) ...
    seam_hull_depth: ... and whose union lies inside its convex hull (90th percentile) at
        most this deeper than the less convex of the two alone: one convex piece, not two
        bodies with the valley between them, are one object and merge [m].
    seam_step: pixel baseline of the seam's fold measure.
    seam_rounds: merge rounds at most.
    """

    depth_jump_rel: float = 0.015
    depth_jump_abs: float = 0.006
    color_split: float = 28.0
    flying_rel: float = 0.02
    flying_abs: float = 0.01
    min_pixels: int = 60
    min_size: float = 0.015
    merge_distance: float = 0.006
    merge_color: float = 18.0
    merge_lightness: float = 1.0
    merge_chroma: float = 0.03
    merge_shading: float = 3.0
    crease: float = 0.35
    crease_step: int = 3
    reattach_distance: float = 0.01
    color_edge: float = 15.0
    color_edge_low: float = 8.0
    color_step: int = 1
    diagonal: bool = False
    convex_fold: float = 0.2
    enclosed: float = 0.3
    enclosed_rounds: int = 4
    cavity: float = 0.6
    color_blur: float = 1.0
    color_lightness: float = 0.3
    seam_share: float = 0.1
    seam_min_pixels: int = 10
    seam_convex: float = 0.05
    seam_convex_fine: float = 0.001
    seam_concave: float = 0.4
    seam_hull_depth: float = 0.002
    seam_step: int = 5
    seam_rounds: int = 3

    def __post_init__(self):
        _validate(
            self,
            skip=("diagonal",),
            positive=("crease_step", "color_step", "seam_step"),
            shares=("enclosed", "cavity", "seam_share"),
            integers=(
                "min_pixels",
                "crease_step",
                "color_step",
                "enclosed_rounds",
                "seam_min_pixels",
                "seam_step",
                "seam_rounds",
            ),
        )


@dataclass(frozen=True)
class ThinObjectConfig:
    """Thin objects lying flat on a support (a pen, a marker, a phone): their pixels lie within
    the support's surface clearance and would count as the surface; a blob of pixels in a
    colour unlike the surface around it that rises above that surface is an object instead
    (see ``environment.thin_object_pixels``).

    Attributes:
        contrast: pixels whose Lab colour (lightness weighted by ``lightness``) differs by more
            than this from the local surface colour (a median over ``5 * ring`` pixels) form
            blobs (0: off) ...
        min_pixels: ... of at least this many pixels at 640x480 (scaled by the image's pixel
            count) ...
        low: ... whose median height lies at least this above the surface in a ring of
            ``ring`` pixels around them [m] ...
        top: ... and their 90th percentile at least this [m].
        lightness: weight of L against a, b.
        ring: [pixels].
    """

    contrast: float = 20.0
    min_pixels: int = 40
    low: float = 0.002
    top: float = 0.004
    lightness: float = 0.5
    ring: int = 6

    def __post_init__(self):
        _validate(self, positive=("ring",), integers=("min_pixels", "ring"))


@dataclass(frozen=True)
class CompletionConfig:
    """Attributes:
    voxel: voxel edge [m].
    carve_margin: a voxel is seen-through when the observed depth lies this much beyond it [m].
    smooth_sigma: Gaussian smoothing of the occupancy before marching cubes [voxels].
    max_voxels: per-object guard; coarser voxels are used above it.
    gap: contested hidden space within this margin of the Voronoi boundary stays empty [m].
    reflect: add the footprint's reflection through its estimated centre (rule 1).
    grazing_fraction: the share of points at each bearing extreme that locates the centre.
    voronoi_cell: rule (4) measures distances to the visible points thinned to one per cell of
        this edge [m] (0: every point); half a voxel changes no decision measurably.
    faceon_ratio: a footprint (visible and reflected) whose depth along the view is below this
        share of the object's smaller visible dimension (width across the view, height above
        the support) is a face seen head-on, whose reflection adds nothing (0: off).
    faceon_depth: such a face is given a hidden depth of this many times that smaller
        dimension (times the sample's face-on factor, ``posterior.faceon_scales``),
        behind its visible points.
    """

    voxel: float = 0.005
    carve_margin: float = 0.006
    smooth_sigma: float = 0.6
    max_voxels: int = 1_500_000
    gap: float = 0.006
    reflect: bool = True
    grazing_fraction: float = 0.02
    voronoi_cell: float = 0.0025
    faceon_ratio: float = 0.35
    faceon_depth: float = 1.0

    def __post_init__(self):
        _validate(
            self,
            positive=("voxel", "max_voxels"),
            shares=("grazing_fraction",),
            integers=("max_voxels",),
            skip=("reflect",),
        )


@dataclass(frozen=True)
class FilterConfig:
    """Which segments are objects at all (``structure.classify_segment``, in this order).

    Attributes:
        min_pixels: a mask with fewer usable, non-environment pixels is skipped [pixels].
        min_height: a segment whose points (95th percentile) rise less than this above its
            support is a remnant of the surface (sensor noise, a bevelled edge), not an object
            [m] ...
        thin_height: ... unless they rise at least this and half of them lie within the
            surface clearance (the pixels of a thin object lying flat, which
            ``environment.thin_object_pixels`` kept off the surface) [m] (0: off).
        wall_sheet: a segment whose points (90 %) lie within this distance of a wall's plane is
            a part of that wall seen outside its rectangle (a side panel between boards) [m].
        max_object_size: completed segments larger than this (any side of their bounding box)
            are fixed environment unless they rest on their support like an object
            (``structure.rests_on_support``) [m] ...
        max_free_size: ... and larger than this they are fixed in any case (nothing a robot
            grasps) [m].
        resting_gap: a segment rests on its support when its mesh's base lies within this of
            the support's top [m].
        min_thickness: completed meshes thinner than this (smallest side of their bounding box)
            are dropped [m] ...
        min_flat_thickness: ... except flat ones lying on their support (their height the
            smallest side, 2 cm or more across) at least this tall (``structure.is_too_thin``)
            [m].
    """

    min_pixels: int = 10
    min_height: float = 0.012
    thin_height: float = 0.003
    wall_sheet: float = 0.03
    max_object_size: float = 0.45
    max_free_size: float = 0.8
    resting_gap: float = 0.02
    min_thickness: float = 0.01
    min_flat_thickness: float = 0.003

    def __post_init__(self):
        _validate(self, positive=("max_object_size", "max_free_size"), integers=("min_pixels",))


@dataclass(frozen=True)
class StructureConfig:
    """Pieces of structure (a shelf's side or back panel seen between objects, a bin's wall)
    kept as fixed environment; see ``structure.is_structure_piece``.

    Attributes:
        sheet_min_points: segments with fewer visible points are never structure [points].
        sheet_min_height: a piece's visible points rise at least this much (2nd to 98th
            percentile) [m].
        sheet_max_tilt: its best-fit plane's normal has |n_z| at most this (within ~11 degrees
            of vertical) [dimensionless].
        sheet_flatness: 90 % of its points lie within this of its plane (a sheet) ... [m]
        sheet_thickness: ... or it is at most this wide in plan (a panel's edge and inner face
            seen together) [m].
        sheet_edge: it stands within this of a side or the back edge of its support [m] ...
        panel_max_angle: ... its plane parallel to that edge up to this angle [degrees].
        sheet_min_span: or (a bin's wall) it spans at least this along its plane ... [m]
        sheet_span_ratio: ... and this many times its height [dimensionless].
        box_pitch: the fixed pieces' collision geometry is boxes covering their voxels at
            this pitch [m] (``real2sim.geometry.boxes.mesh_boxes``) ...
        max_boxes: ... coarsened (1.5x pitch) until at most this many boxes remain [boxes]
            (each box stands up to half a cell proud of the part: at 400, a bin's walls went to
            11 mm cells and the objects beside them started 5-7 mm inside; fixed set, coda
            pose retention 0.830 -> 0.857 at 1500, geometric 0.848 -> 0.852).
    """

    sheet_min_points: int = 20
    sheet_min_height: float = 0.04
    sheet_max_tilt: float = 0.2
    sheet_flatness: float = 0.008
    sheet_thickness: float = 0.03
    sheet_edge: float = 0.04
    panel_max_angle: float = 25.0
    sheet_min_span: float = 0.15
    sheet_span_ratio: float = 1.5
    box_pitch: float = 0.005
    max_boxes: int = 1500

    def __post_init__(self):
        _validate(
            self,
            shares=("sheet_max_tilt",),
            angles=("panel_max_angle",),
            positive=("box_pitch", "max_boxes"),
            integers=("sheet_min_points", "max_boxes"),
        )


@dataclass(frozen=True)
class ContainerConfig:
    """A segment on the walls and floor of a box is a bin (fixed environment); see
    ``structure.is_container``.

    Attributes:
        min_points: segments with fewer visible points are never containers [points].
        min_side: the minimum-area rectangle of its points is at least this on both sides [m].
        wall: points within this of the rectangle's boundary lie on a wall [m] ...
        floor: ... and points within this above the completed segment's bottom on its floor [m].
        fraction: at least this share of its points lie on a wall or its floor.
    """

    min_points: int = 50
    min_side: float = 0.2
    wall: float = 0.03
    floor: float = 0.025
    fraction: float = 0.8

    def __post_init__(self):
        _validate(self, shares=("fraction",), integers=("min_points",))


@dataclass(frozen=True)
class SupportConfig:
    """The support under each object: the one seen, another object, or an inferred slab; see
    ``support.py``.

    Attributes:
        below_slack: a support plane is below a segment when its height is at most the
            segment's 1st-percentile z plus twice the surface clearance plus this [m].
        patch_margin: the support whose patch contains the segment's centroid, within this
            margin, is preferred [m].
        float_gap: a completed object whose base is this much above its support, and not on
            another object, rests on something the camera did not see (a board seen edge-on,
            merged into the object's segment): a support is inferred under it [m].
        stack_gap: an object rests on another when the other's surface lies within this of its
            base's height straight below it (a downward ray from this high above) ... [m]
        stack_fraction: ... under at least this share of its base's vertices ...
        base_band: ... its base being the vertices within this of its lowest point [m].
        footprint_pad: an inferred support slab is this much longer and wider than the object's
            footprint (half on each side) [m]; its thickness is the environment's wall
            thickness.
        max_occupied: no slab is inferred where the other free objects fill more than this
            share of its volume (the object leans on them).
    """

    below_slack: float = 0.01
    patch_margin: float = 0.03
    float_gap: float = 0.05
    stack_gap: float = 0.015
    stack_fraction: float = 0.1
    base_band: float = 0.005
    footprint_pad: float = 0.02
    max_occupied: float = 0.05

    def __post_init__(self):
        _validate(self, shares=("stack_fraction", "max_occupied"))


@dataclass(frozen=True)
class FragmentConfig:
    """A completed object smaller than ``volume`` within ``gap`` of a larger one is a piece of
    it split off by the segmentation (a handle, a rim seen apart) and joins its body: a free
    body of a few grams wedged against a neighbour is thrown out of the scene by the contact
    solver. See ``fragments.join_fragments``.

    Attributes:
        volume: fragments are smaller than this (mesh volume, or bounding-box volume where the
            mesh is not watertight) [m^3].
        gap: and within this surface distance of their host [m].
        rider_volume: so is an object smaller than this [m^3] whose base is more than
            ``rider_height`` [m] above the support it was completed on: it stands on no support
            of its own and leans or sits on its host (a bag's light top edge, a toy brick's lit
            stud, cut off by the colour cue; 0 = off) ...
        rider_gap: ... and joins the nearest larger object within this of its surface [m] (its
            host's completion leaves room where its pixels were cut out: 1.1-1.3 cm on the four
            riders of the 9 UCN frames, each of which toppled or was anchored on its own).
    """

    volume: float = 5e-6
    gap: float = 0.01
    rider_volume: float = 25e-6
    rider_height: float = 0.005
    rider_gap: float = 0.02

    def __post_init__(self):
        _validate(self)


@dataclass(frozen=True)
class ClearanceConfig:
    """Objects are cut clear of the environment parts; see ``clearance.clear_of_environment``.

    Attributes:
        min_overlap: overlaps below this volume are left alone [m^3].
        max_lost: objects that lose more than this share of their volume are dropped.
        min_piece: of an object cut in pieces the largest is kept if it holds at least this
            share of the object's volume; else the object is dropped.
    """

    min_overlap: float = 1e-9
    max_lost: float = 0.8
    min_piece: float = 0.2

    def __post_init__(self):
        _validate(self, shares=("max_lost", "min_piece"))


@dataclass(frozen=True)
class UnseenTopConfig:
    """The structure above the image's top border; see ``unseen_top.unseen_top``.

    Attributes:
        border: a wall whose seen pixels reach the top ``border`` share of the image's rows
            is cut by the border.
        min_up: the rule applies when the image's up direction has at least this world z
            component (an upright camera: the top border looks up).
        height: how far the box continues the cut walls upward [m] (0: off).
        clearance: the box starts at least this far above every object in its footprint [m].
    """

    border: float = 0.01
    min_up: float = 0.7
    height: float = 0.10
    clearance: float = 0.01

    def __post_init__(self):
        _validate(self, shares=("border", "min_up"))


@dataclass(frozen=True)
class GeometricConfig:
    """All settings of the geometric backend, one nested config per stage or rule.

    Attributes:
        environment: plane detection, slabs, the pixels the environment explains (step 1).
        segmentation: mask-free instances (step 2).
        thin: thin objects lying flat, kept off the support's surface (steps 1 and 4).
        completion: free-space carving (step 3).
        filters: which segments are objects, too small, or too large (step 4).
        structure: structure pieces seen between objects (step 4).
        container: bins and trays segmented whole (step 4).
        support: supports seen, stacked or inferred (step 4).
        fragments: small pieces that join their host (step 4).
        clearance: objects cut clear of the environment (step 4).
        unseen_top: the structure above the image's top border (step 4).
    """

    environment: EnvironmentConfig = field(default_factory=EnvironmentConfig)
    segmentation: SegmentationConfig = field(default_factory=SegmentationConfig)
    thin: ThinObjectConfig = field(default_factory=ThinObjectConfig)
    completion: CompletionConfig = field(default_factory=CompletionConfig)
    filters: FilterConfig = field(default_factory=FilterConfig)
    structure: StructureConfig = field(default_factory=StructureConfig)
    container: ContainerConfig = field(default_factory=ContainerConfig)
    support: SupportConfig = field(default_factory=SupportConfig)
    fragments: FragmentConfig = field(default_factory=FragmentConfig)
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)
    unseen_top: UnseenTopConfig = field(default_factory=UnseenTopConfig)

    def __post_init__(self):
        for f in fields(self):
            v = getattr(self, f.name)
            if not isinstance(v, globals()[f.type]):
                raise InputError(f"GeometricConfig.{f.name} = {v!r}: expected a {f.type}.")
