"""Rerun recordings of a run: one entity tree on the simulated-time timeline.

Entity tree (``sim_time`` is a duration timeline, seconds of simulated time)::

    world                      static Transform3D scale (1, -1): y up on screen
    world/robots/<id>          Points2D position + Arrows2D heading (ground truth)
    world/routes/<id>          LineStrips2D: route so far, downsampled
    world/targets/<id>         Points2D: the point the robot tracks
    world/reference            Points2D + Arrows2D + LineStrips2D: formation reference
    errors/<id>/e_l            Scalars: distance error [m]
    errors/<id>/e_theta        Scalars: orientation error [rad]
    errors/<id>/e_r            Scalars
    events                     TextLog: phase changes, faults (start, end), relinks

Each robot keeps one colour everywhere (tab10 by its index in the scenario,
as in recording/plots.py). Two writers:

- :func:`log_result` logs a whole :class:`~flexform.analysis.result.EngineResult`
  with ``send_columns`` (one call per entity, not per sample): ``flexform sim``.
- :class:`Recorder` streams a live run; it buffers samples and sends them
  every ``flush_every`` seconds of simulated time. Only the supervisor logs:
  ground truth from the world's truth message, targets and errors from the
  robots' states, the reference, events and the blueprint (robots and the
  world never import rerun). A live recording writes ``.rrd`` parts (same
  application and recording id) and :func:`merge_rrd` joins them into
  ``run.rrd`` at the end, so a writer that crashes cannot damage what was
  written before (see docs/rerun.md).

Modules: tree (entity paths, colours, blueprint), send (routes, column
senders, scenario events), tools (viewer servers, .rrd files), recorder
(the live Recorder), results (whole results, the recording of a run).

``import rerun`` costs about 95 MB and 0.4 s, so it happens inside the
functions here, never at import time: robot processes never pay it.
"""

from flexform.recording.rerun_log.recorder import (  # noqa: F401
    Recorder,
)
from flexform.recording.rerun_log.results import log_result, result_events, save_run  # noqa: F401
from flexform.recording.rerun_log.send import (  # noqa: F401
    Route,
    event_text,
    route_updates,
    scenario_events,
)
from flexform.recording.rerun_log.tools import (  # noqa: F401
    grpc_url,
    listening,
    merge_rrd,
    recording_entities,
    recording_ids,
    rerun_executable,
    run_parts,
    tool_env,
    verify_rrd,
)
from flexform.recording.rerun_log.tree import (  # noqa: F401
    APP_ID,
    ARROW_RADIUS,
    CLOSE_FLUSH_TIMEOUT,
    DEFAULT_GRPC_PORT,
    DEFAULT_WEB_PORT,
    ERROR_FIELDS,
    EVENT_LEVELS,
    EVENTS_PATH,
    FLUSH_EVERY,
    HEADING_LENGTH,
    PALETTE,
    REFERENCE_COLOR,
    REFERENCE_DRAW_ORDER,
    REFERENCE_PATH,
    REFERENCE_RADIUS,
    ROBOT_RADIUS,
    ROUTE_DT,
    ROUTE_MAX_POINTS,
    ROUTE_PERIOD,
    ROUTE_RADIUS,
    SERVER_SETTLE,
    SERVER_START_TIMEOUT,
    TARGET_RADIUS,
    TIMELINE,
    VIEWER_MODES,
    RerunToolError,
    default_blueprint,
    error_path,
    expected_entities,
    new_recording_id,
    robot_color,
    robot_path,
    route_path,
    safety_path,
    target_path,
)
