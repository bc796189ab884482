"""Pydantic schemas of the API (request and response bodies); job request bodies come from the kinds."""

from __future__ import annotations

import datetime as dt
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field

from app.db.models import JobStatus
from app.engine.merge import MergeParams
from app.jobs import REGISTRY
from app.jobs.base import DbId, params_field

Units = Literal["bits", "nats"]
#: Text without NUL characters (PostgreSQL text cannot hold them); a name also needs a visible character.
TEXT_PATTERN = r"^[^\x00]*$"
NAME_PATTERN = r"^[^\x00]*[^\x00\s][^\x00]*$"
Role = Literal["reader", "contributor", "admin"]


class _Out(BaseModel):
    model_config = ConfigDict(from_attributes=True)


class QueueStatus(BaseModel):
    queued: int
    running: int
    oldest_queued_age_s: float | None = Field(description="age of the oldest queued job; null if none")
    live_workers: int = Field(description="workers whose heartbeat is younger than a lease")


class Health(BaseModel):
    status: Literal["ok", "no-worker"]
    database: Literal["ok"]
    queue: QueueStatus


# -- sites --------------------------------------------------------------------------------------------
MapJoining = Literal["automatic", "manual"]
_JOINING = (
    "how contributions (uploaded maps, finished FootSLAM walk jobs) join the site map: automatic, each "
    "by a join job as it comes; manual, held until POST /v1/sites/{id}/map/join"
)


class SiteCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    name: str = Field(min_length=1, max_length=200, pattern=NAME_PATTERN)
    description: str = Field("", max_length=10_000, pattern=TEXT_PATTERN)
    map_joining: MapJoining = Field("automatic", description=_JOINING)


class SiteUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    map_joining: MapJoining = Field(description=_JOINING)


class SiteOut(_Out):
    id: int
    name: str
    description: str
    created_at: dt.datetime
    map_joining: MapJoining = Field("automatic", description=_JOINING)


class Page(BaseModel):
    total: int
    limit: int
    offset: int


class SitePage(Page):
    items: list[SiteOut]


# -- site maps ----------------------------------------------------------------------------------------
class SiteTransform(BaseModel):
    """A contribution's frame into the site frame: rotate about its origin, then shift."""

    rotation_rad: float
    tx_m: float
    ty_m: float


class SiteMapContributionOut(BaseModel):
    id: int
    kind: Literal["map", "walk"] = Field(description="an uploaded map, or a FootSLAM walk job's map")
    map_id: int | None = Field(description="the contributed map (null once deleted)")
    walk_id: int | None
    source_job_id: int | None = Field(description="the FootSLAM job that made a walk's map")
    join_job_id: int | None = Field(description="the site_map_join or merge_maps job joining it")
    status: Literal["pending", "held", "merged", "not_merged", "failed"] = Field(
        description="pending: its join job is queued or running; held: manual joining; failed: its join "
        "job failed or was cancelled"
    )
    reason: str | None = Field(description="why it was not merged (or why its join failed)")
    version: int | None = Field(description="the version it joined, or that was current when left out")
    transform: SiteTransform | None = Field(description="its transform into the site frame (merged)")
    shared_hexes: int | None = Field(description="hexagons its best alignment shares with the site map")
    alignment_bits_per_hex: float | None = Field(
        description="its best alignment's relative map entropy (eq. 35/37) per shared hexagon over the "
        "square root of the contributions merged before it, bits; above the join's limit it is not "
        "merged (null: it founded the map, or was never aligned)"
    )
    created_at: dt.datetime
    joined_at: dt.datetime | None


class SiteMapContributionPage(Page):
    items: list[SiteMapContributionOut]


class SiteMapOut(BaseModel):
    """The current version of a site's map."""

    site_id: int
    version: int
    map_id: int
    hexes: int
    map_entropy_bits: float = Field(description="eq. 26")
    step_entropy_rate_bits: float = Field(description="eq. 32")
    created_at: dt.datetime
    contributions: list[SiteMapContributionOut] = Field(description="the contributions in it")


class NotMergedOut(BaseModel):
    contribution_id: int
    reason: str | None


class SiteMapVersionOut(BaseModel):
    version: int
    map_id: int
    change: Literal["contribution_added", "maps_merged", "rebuild"]
    job_id: int | None = Field(description="the job that made it")
    map_entropy_bits: float = Field(description="eq. 26")
    step_entropy_rate_bits: float = Field(description="eq. 32")
    relative_map_entropy_bits: float | None = Field(
        description="d_KL(this version || the previous one), eq. 35 with the corrected eq. 37; null for "
        "version 1"
    )
    created_at: dt.datetime
    added: list[int] = Field(description="the contributions this version added")
    not_merged: list[NotMergedOut] = Field(description="contributions left out while it was current")


class SiteMapVersionPage(Page):
    items: list[SiteMapVersionOut]


class SuggestionHex(BaseModel):
    q: int
    r: int


class SuggestedArea(BaseModel):
    """An area to walk: frontier or thinly walked hexagons of the site map, grouped."""

    rank: int = Field(description="1: the highest expected gain")
    kind: Literal["frontier", "thin"] = Field(
        description="frontier: holds a visited hexagon whose eq. 18 probability of stepping into "
        "unmapped hexagons is high; thin: hexagons of low total count"
    )
    x_m: float = Field(description="centre of the area (mean of its hexagon centres), site frame")
    y_m: float = Field(description="centre of the area (mean of its hexagon centres), site frame")
    expected_gain_bits: float = Field(
        description="expected drop of the site map's map entropy (eq. 26) if each of its hexagons saw "
        "`crossings` more crossings drawn from its Dirichlet-multinomial posterior predictive"
    )
    hexes: list[SuggestionHex]


class SiteMapHex(BaseModel):
    """One hexagon of the site map's entropy layer."""

    q: int
    r: int
    entropy_bits: float = Field(description="eq. 28: entropy of Dir(C_i + alpha)")
    total_count: float = Field(description="C_i, the sum of its six edge counts (fractional: eq. 9)")
    expected_gain_bits: float = Field(
        description="expected drop of the map entropy (eq. 26) for `crossings` more crossings of it"
    )
    kind: Literal["frontier", "thin"] | None = Field(description="null: neither frontier nor thin")


class SiteMapSuggestions(BaseModel):
    """Where to walk next: the site map's per-hexagon entropy layer (eq. 28) and the areas where more
    walks would lower its map entropy (eq. 26) most (app/engine/suggestions.py has the definitions)."""

    site_id: int
    version: int = Field(description="the site map version these are of")
    map_id: int
    units: Literal["bits"]
    hex_radius_m: float
    crossings: int = Field(description="the k more crossings per hexagon the gains are for")
    map_entropy_bits: float = Field(description="eq. 26 of the site map")
    total_areas: int = Field(description="areas found, of which the first `limit` are listed")
    areas: list[SuggestedArea] = Field(description="ranked by expected gain, highest first")
    hexes: list[SiteMapHex] = Field(description="every hexagon of the site map, in (q, r) order")


class RebuildRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    params: params_field(MergeParams) = Field(  # type: ignore[valid-type]
        default_factory=dict, description="the merge's parameters (app/engine/merge.py)"
    )


class JoinQueued(BaseModel):
    site_id: int
    contribution_ids: list[int] = Field(
        description="the contributions now queued to join (held, or their join job failed or was cancelled)"
    )


# -- walks --------------------------------------------------------------------------------------------
class WalkOut(_Out):
    id: int
    site_id: int
    name: str
    filename: str
    n_steps: int = Field(description="number of steps in the walk")
    length_m: float = Field(description="total horizontal distance walked, metres")
    created_at: dt.datetime
    status: str = Field(
        "ready",
        description='"ready"; an IMU upload is "pending" until its imu_to_walk job has stored the steps '
        '(n_steps and length_m are 0 until then), "failed" if that job failed',
    )
    job_id: int | None = Field(None, description="the imu_to_walk job converting an IMU upload")


class WalkPage(Page):
    items: list[WalkOut]


class StartPose(BaseModel):
    x_m: float
    y_m: float
    heading_rad: float


class Step(BaseModel):
    dx_m: float
    dy_m: float
    t_s: float | None = None
    dz_m: float | None = None
    heading_sigma_rad: float | None = Field(
        None, description="IMU walks: standard deviation of the heading change over the stride, rad"
    )
    pos_sigma_m: float | None = Field(
        None, description="IMU walks: standard deviation of the stride per horizontal axis, m"
    )
    flag: int | None = Field(
        None,
        description="IMU walks: gait-check bits (1 a re-detected stance, 2 split at a velocity minimum, "
        "4 still implausibly long)",
    )


class WalkLevel(BaseModel):
    level: int = Field(description="0 the start floor, numbered by height; below it negative")
    height_m: float = Field(description="the floor's height above the start floor, metres")
    positions: int = Field(description="walk positions (the start and the end of every step) on this level")


class WalkLevelChange(BaseModel):
    start_step: int = Field(description="position index where the change starts (0 = the start)")
    end_step: int = Field(description="position index where the walker is on the new level")
    from_level: int
    to_level: int
    dz_m: float = Field(description="height change between the two floors, metres")
    horizontal_m: float = Field(description="horizontal distance walked during the change, metres")
    kind: Literal["stairs", "ramp", "lift"]


class WalkLevels(BaseModel):
    """The floors a walk walks on and its level changes, found from its heights (dz_m)."""

    walk_id: int
    has_heights: bool = Field(description="whether the walk has a dz_m column (without: one level)")
    levels: list[WalkLevel]
    changes: list[WalkLevelChange]


class WalkSteps(Page):
    walk_id: int
    start: StartPose
    steps: list[Step]


# -- maps ---------------------------------------------------------------------------------------------
class MapHex(BaseModel):
    q: int
    r: int
    counts: list[float] = Field(min_length=6, max_length=6)


class MapFile(BaseModel):
    """The feetslam-hexmap v1 map file (see app/engine/transition_map.py)."""

    format: Literal["feetslam-hexmap"]
    version: Literal[1]
    hex_radius_m: float = Field(gt=0)
    alpha: float = Field(gt=0)
    hexes: list[MapHex]


class MapOut(BaseModel):
    id: int
    site_id: int | None
    name: str
    origin: Literal["uploaded", "job"] = Field(description="uploaded by a client, or made by job `job_id`")
    job_id: int | None
    role: str = Field(description="which output of its job the map is (accumulated, best, ...)")
    hexes: int
    hex_radius_m: float
    alpha: float
    created_at: dt.datetime

    @classmethod
    def of(cls, row) -> MapOut:
        return cls(
            id=row.id,
            site_id=row.site_id,
            name=row.name,
            origin=row.origin,
            job_id=row.job_id,
            role=row.role,
            hexes=row.n_hexes,
            hex_radius_m=row.hex_radius_m,
            alpha=row.alpha,
            created_at=row.created_at,
        )


class MapPage(Page):
    items: list[MapOut]


class LevelEntropy(BaseModel):
    level: int = Field(description="the level (0: the start floor)")
    height_m: float | None = Field(description="its floor height above the start floor, where known")
    cells: int = Field(description="its prisms: hexagons with eight faces (six sides, up, down)")
    map_entropy: float = Field(description="eq. 26 over the level's prisms, alpha on all eight faces")
    step_entropy_rate: float = Field(description="eq. 32 over the level's prisms")


class MapEntropy(BaseModel):
    map_id: int
    hexes: int = Field(description="the cells eq. 26 averages over: hexagons, or a multi-level map's prisms")
    map_entropy: float = Field(
        description="eq. 26: mean Dirichlet entropy of the hexagons (of a multi-level map: of every prism "
        "of the building over its eight faces)"
    )
    step_entropy_rate: float = Field(description="eq. 32 (of a multi-level map: the walk over the prisms)")
    units: Units
    levels: list[LevelEntropy] | None = Field(
        default=None, description="a multi-level map's figures per level (absent for a 2-D map)"
    )


class HexEntropy(BaseModel):
    q: int
    r: int
    map_entropy: float = Field(description="eq. 28: entropy of Dir(C_i + alpha)")
    step_entropy: float = Field(description="eq. 31 (with its sum): entropy of the six edge probabilities")


class HexEntropies(BaseModel):
    """One page of a map's hexagons in (q, r) order; ``total`` hexagons in all."""

    map_id: int
    units: Units
    total: int
    limit: int
    offset: int
    hexes: list[HexEntropy]


class CommonEntropyRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")

    map_ids: list[DbId] = Field(min_length=1, max_length=100)
    units: Units = "bits"


class CommonEntropyItem(BaseModel):
    map_id: int
    map_entropy: float
    step_entropy_rate: float


class CommonEntropy(BaseModel):
    units: Units
    hexes: int = Field(description="size of the common (union) hexagon set, paper 5.1.2")
    maps: list[CommonEntropyItem]


class MapComparison(BaseModel):
    map_id: int
    other_id: int
    hexes: int = Field(description="size of the union of both maps' hexagons")
    relative_map_entropy: float = Field(description="eq. 35 with the corrected eq. 37")
    relative_step_entropy_rate: float = Field(description="eq. 40")
    units: Units


# -- jobs ---------------------------------------------------------------------------------------------
_requests = tuple(kind.request_model for kind in REGISTRY.values() if kind.request_model is not None)
if len(_requests) == 1:
    JobRequest = _requests[0]
else:
    JobRequest = Annotated[Union[_requests], Field(discriminator="kind")]  # noqa: UP007


class JobOut(_Out):
    id: int
    kind: str
    status: JobStatus = Field(description="waiting: its child jobs run; it holds no worker meanwhile")
    parent_id: int | None = Field(description="the job that created this one (a Turbo FeetSLAM round)")
    progress: float = Field(ge=0, le=1)
    message: str
    site_id: int | None
    inputs: dict[str, Any]
    params: dict[str, Any]
    result: dict[str, Any] | None = Field(
        description="ids of the maps made, transforms, figures; null until the job succeeds, except a "
        "Turbo FeetSLAM job's, which holds the rounds finished so far while it waits and keeps them if "
        "it is cancelled or fails later. Turbo FeetSLAM: 'rounds' (each round's map_entropy and "
        "step_entropy_rate, bits, are of its stored map map_id; working_map_entropy_bits, "
        "working_step_entropy_rate_bits and relative_map_entropy of its merge in the working frame, the "
        "first map's), 'result_round' (the round of lowest merged map entropy, whose map is maps.merged "
        "and whose paths, transforms and per-walk figures the result holds) and 'result_reason' (why), "
        "and 'walks', one per walk: walk_id, round0_map_entropy_bits (its own round-0 map), "
        "last_round_log_evidence_nats (of the result round's runs), rotation_rad, tx_m, ty_m (its "
        "transform into the common frame), merged, not_merged_reason (a walk that shares no area with "
        "the others is left out of the merge). Localize: the path's frame ('site'), site_map_version and "
        "map_id it was localised on, start (x_m, y_m, heading_rad) and start_from (given or aligned), "
        "transform (aligned: the walk's frame into the site frame), start_candidates (each tried start "
        "with its alignment score, bits, and its run's log evidence, nats) and chosen_candidate, and "
        "the confidence: log_evidence_per_step_nats against own_log_evidence_per_step_nats (the walk "
        "alone) and their difference evidence_gain_per_step_nats, end_spread_m (particles at the last "
        "step), mapped_step_frac (poses in hexagons the site map holds)"
    )
    error: str | None
    attempts: int
    max_attempts: int
    cancel_requested: bool
    created_at: dt.datetime
    started_at: dt.datetime | None = Field(description="its first claim by a worker, kept across re-claims")
    finished_at: dt.datetime | None


class JobPage(Page):
    items: list[JobOut]


class JobPath(BaseModel):
    """The best particle's poses, start included (steps_done + 1 of them)."""

    job_id: int
    particle: int
    x_m: list[float]
    y_m: list[float]
    heading_rad: list[float]
    z_m: list[float] | None = Field(
        default=None, description="a walk through floors: the measured height of each pose (absent in 2-D)"
    )
    level: list[int] | None = Field(
        default=None, description="a walk through floors: the level of each pose (absent in 2-D)"
    )


class JobLocalization(BaseModel):
    """The best particle's path of a finished localize job in the site frame (the site map's frame),
    start included, and whether each pose lies in a hexagon the site map holds."""

    job_id: int
    site_id: int
    site_map_version: int = Field(description="the site map version the walk was localised on")
    map_id: int = Field(description="that version's map")
    particle: int
    x_m: list[float]
    y_m: list[float]
    heading_rad: list[float]
    in_mapped_hex: list[bool]


class WalkPath(BaseModel):
    """One walk's best path in the common frame, start included."""

    x_m: list[float]
    y_m: list[float]
    heading_rad: list[float]


class JobPaths(BaseModel):
    """Every walk's best path by walk id: a Turbo FeetSLAM job's in its common frame (the reference walk's
    frame, the frame of its merged map; the latest merged round's), a FootSLAM job's one walk's."""

    job_id: int
    paths: dict[str, WalkPath]


class EntropySeries(BaseModel):
    """Map entropy (eq. 26) and step entropy rate (eq. 32) of the accumulated map during the run."""

    job_id: int
    units: Units
    step: list[int]
    map_entropy: list[float]
    step_entropy_rate: list[float]
    hexes: list[int]


# -- access keys --------------------------------------------------------------------------------------
class KeyCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    site_id: DbId | None = Field(
        None, description="the key's site; omitted: the caller's site (null: global)"
    )
    role: Role
    name: str = Field("", max_length=200, pattern=TEXT_PATTERN, description="what the key is for")


class KeyOut(_Out):
    id: str = Field(description="the key's public id (the part after fs_)")
    site_id: int | None = Field(description="None: a global key (every site)")
    role: Role
    name: str
    created_at: dt.datetime
    revoked_at: dt.datetime | None


class KeyCreated(KeyOut):
    key: str = Field(description="the key itself, fs_<id>_<secret>: shown this once, stored only hashed")


class KeyPage(Page):
    items: list[KeyOut]


class CurrentKey(BaseModel):
    id: str
    site_id: int | None
    role: Role


class SessionCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    key: str = Field(min_length=1, max_length=200, pattern=TEXT_PATTERN)
