from cloudsketch.v1 import common_pb2 as _common_pb2
from cloudsketch.v1 import retrieval_pb2 as _retrieval_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class CreateSessionRequest(_message.Message):
    __slots__ = ("cloud",)
    CLOUD_FIELD_NUMBER: _ClassVar[int]
    cloud: _common_pb2.PointCloud
    def __init__(self, cloud: _Optional[_Union[_common_pb2.PointCloud, _Mapping]] = ...) -> None: ...

class SessionInfo(_message.Message):
    __slots__ = ("session_id", "cloud_points", "cloud_center", "cloud_scale", "iterations", "current_iteration", "current_model_id", "created_unix", "expires_unix")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    CLOUD_POINTS_FIELD_NUMBER: _ClassVar[int]
    CLOUD_CENTER_FIELD_NUMBER: _ClassVar[int]
    CLOUD_SCALE_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CURRENT_ITERATION_FIELD_NUMBER: _ClassVar[int]
    CURRENT_MODEL_ID_FIELD_NUMBER: _ClassVar[int]
    CREATED_UNIX_FIELD_NUMBER: _ClassVar[int]
    EXPIRES_UNIX_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    cloud_points: int
    cloud_center: _common_pb2.Vec3
    cloud_scale: float
    iterations: int
    current_iteration: int
    current_model_id: str
    created_unix: float
    expires_unix: float
    def __init__(self, session_id: _Optional[str] = ..., cloud_points: _Optional[int] = ..., cloud_center: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., cloud_scale: _Optional[float] = ..., iterations: _Optional[int] = ..., current_iteration: _Optional[int] = ..., current_model_id: _Optional[str] = ..., created_unix: _Optional[float] = ..., expires_unix: _Optional[float] = ...) -> None: ...

class GetSessionRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class SubmitSketchRequest(_message.Message):
    __slots__ = ("session_id", "sketch", "strokes", "reuse_contours", "camera", "k", "category", "sketch_seconds", "request_id")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    STROKES_FIELD_NUMBER: _ClassVar[int]
    REUSE_CONTOURS_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    K_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    SKETCH_SECONDS_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    sketch: _common_pb2.Image
    strokes: _common_pb2.Strokes
    reuse_contours: bool
    camera: _common_pb2.Camera
    k: int
    category: str
    sketch_seconds: float
    request_id: str
    def __init__(self, session_id: _Optional[str] = ..., sketch: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., strokes: _Optional[_Union[_common_pb2.Strokes, _Mapping]] = ..., reuse_contours: _Optional[bool] = ..., camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ..., k: _Optional[int] = ..., category: _Optional[str] = ..., sketch_seconds: _Optional[float] = ..., request_id: _Optional[str] = ...) -> None: ...

class HitWithThumbnail(_message.Message):
    __slots__ = ("hit", "thumbnail", "fit_error", "fused_score")
    HIT_FIELD_NUMBER: _ClassVar[int]
    THUMBNAIL_FIELD_NUMBER: _ClassVar[int]
    FIT_ERROR_FIELD_NUMBER: _ClassVar[int]
    FUSED_SCORE_FIELD_NUMBER: _ClassVar[int]
    hit: _retrieval_pb2.Hit
    thumbnail: _common_pb2.Image
    fit_error: float
    fused_score: float
    def __init__(self, hit: _Optional[_Union[_retrieval_pb2.Hit, _Mapping]] = ..., thumbnail: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., fit_error: _Optional[float] = ..., fused_score: _Optional[float] = ...) -> None: ...

class SubmitSketchResponse(_message.Message):
    __slots__ = ("iteration", "hits")
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    HITS_FIELD_NUMBER: _ClassVar[int]
    iteration: int
    hits: _containers.RepeatedCompositeFieldContainer[HitWithThumbnail]
    def __init__(self, iteration: _Optional[int] = ..., hits: _Optional[_Iterable[_Union[HitWithThumbnail, _Mapping]]] = ...) -> None: ...

class GetProgressRequest(_message.Message):
    __slots__ = ("session_id", "request_id")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    request_id: str
    def __init__(self, session_id: _Optional[str] = ..., request_id: _Optional[str] = ...) -> None: ...

class SubmitProgress(_message.Message):
    __slots__ = ("request_id", "state", "stage", "stage_index", "stage_count", "iteration", "elapsed_s", "detail")
    class State(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
        __slots__ = ()
        STATE_UNSPECIFIED: _ClassVar[SubmitProgress.State]
        RUNNING: _ClassVar[SubmitProgress.State]
        STORED: _ClassVar[SubmitProgress.State]
        ENDED: _ClassVar[SubmitProgress.State]
    STATE_UNSPECIFIED: SubmitProgress.State
    RUNNING: SubmitProgress.State
    STORED: SubmitProgress.State
    ENDED: SubmitProgress.State
    REQUEST_ID_FIELD_NUMBER: _ClassVar[int]
    STATE_FIELD_NUMBER: _ClassVar[int]
    STAGE_FIELD_NUMBER: _ClassVar[int]
    STAGE_INDEX_FIELD_NUMBER: _ClassVar[int]
    STAGE_COUNT_FIELD_NUMBER: _ClassVar[int]
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    ELAPSED_S_FIELD_NUMBER: _ClassVar[int]
    DETAIL_FIELD_NUMBER: _ClassVar[int]
    request_id: str
    state: SubmitProgress.State
    stage: str
    stage_index: int
    stage_count: int
    iteration: int
    elapsed_s: float
    detail: str
    def __init__(self, request_id: _Optional[str] = ..., state: _Optional[_Union[SubmitProgress.State, str]] = ..., stage: _Optional[str] = ..., stage_index: _Optional[int] = ..., stage_count: _Optional[int] = ..., iteration: _Optional[int] = ..., elapsed_s: _Optional[float] = ..., detail: _Optional[str] = ...) -> None: ...

class ChooseModelRequest(_message.Message):
    __slots__ = ("session_id", "iteration", "hit_index")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    HIT_INDEX_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    iteration: int
    hit_index: int
    def __init__(self, session_id: _Optional[str] = ..., iteration: _Optional[int] = ..., hit_index: _Optional[int] = ...) -> None: ...

class ChooseModelResponse(_message.Message):
    __slots__ = ("iteration", "model_id", "pose", "fitness", "inlier_rmse", "overlay_before", "overlay_after")
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    MODEL_ID_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    FITNESS_FIELD_NUMBER: _ClassVar[int]
    INLIER_RMSE_FIELD_NUMBER: _ClassVar[int]
    OVERLAY_BEFORE_FIELD_NUMBER: _ClassVar[int]
    OVERLAY_AFTER_FIELD_NUMBER: _ClassVar[int]
    iteration: int
    model_id: str
    pose: _common_pb2.Matrix4
    fitness: float
    inlier_rmse: float
    overlay_before: _common_pb2.Image
    overlay_after: _common_pb2.Image
    def __init__(self, iteration: _Optional[int] = ..., model_id: _Optional[str] = ..., pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., fitness: _Optional[float] = ..., inlier_rmse: _Optional[float] = ..., overlay_before: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., overlay_after: _Optional[_Union[_common_pb2.Image, _Mapping]] = ...) -> None: ...

class SessionContoursRequest(_message.Message):
    __slots__ = ("session_id", "camera")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    camera: _common_pb2.Camera
    def __init__(self, session_id: _Optional[str] = ..., camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ...) -> None: ...

class SessionContoursResponse(_message.Message):
    __slots__ = ("image", "strokes")
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    STROKES_FIELD_NUMBER: _ClassVar[int]
    image: _common_pb2.Image
    strokes: _common_pb2.Strokes
    def __init__(self, image: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., strokes: _Optional[_Union[_common_pb2.Strokes, _Mapping]] = ...) -> None: ...

class RevertRequest(_message.Message):
    __slots__ = ("session_id", "iteration")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    ITERATION_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    iteration: int
    def __init__(self, session_id: _Optional[str] = ..., iteration: _Optional[int] = ...) -> None: ...

class ListIterationsRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class IterationRecord(_message.Message):
    __slots__ = ("index", "camera", "hits", "chosen_model_id", "chosen_score", "pose", "fitness", "inlier_rmse", "sketch_seconds", "timings", "has_contours")
    class TimingsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    INDEX_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    HITS_FIELD_NUMBER: _ClassVar[int]
    CHOSEN_MODEL_ID_FIELD_NUMBER: _ClassVar[int]
    CHOSEN_SCORE_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    FITNESS_FIELD_NUMBER: _ClassVar[int]
    INLIER_RMSE_FIELD_NUMBER: _ClassVar[int]
    SKETCH_SECONDS_FIELD_NUMBER: _ClassVar[int]
    TIMINGS_FIELD_NUMBER: _ClassVar[int]
    HAS_CONTOURS_FIELD_NUMBER: _ClassVar[int]
    index: int
    camera: _common_pb2.Camera
    hits: _containers.RepeatedCompositeFieldContainer[_retrieval_pb2.Hit]
    chosen_model_id: str
    chosen_score: float
    pose: _common_pb2.Matrix4
    fitness: float
    inlier_rmse: float
    sketch_seconds: float
    timings: _containers.ScalarMap[str, float]
    has_contours: bool
    def __init__(self, index: _Optional[int] = ..., camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ..., hits: _Optional[_Iterable[_Union[_retrieval_pb2.Hit, _Mapping]]] = ..., chosen_model_id: _Optional[str] = ..., chosen_score: _Optional[float] = ..., pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., fitness: _Optional[float] = ..., inlier_rmse: _Optional[float] = ..., sketch_seconds: _Optional[float] = ..., timings: _Optional[_Mapping[str, float]] = ..., has_contours: _Optional[bool] = ...) -> None: ...

class ListIterationsResponse(_message.Message):
    __slots__ = ("iterations", "current_iteration")
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    CURRENT_ITERATION_FIELD_NUMBER: _ClassVar[int]
    iterations: _containers.RepeatedCompositeFieldContainer[IterationRecord]
    current_iteration: int
    def __init__(self, iterations: _Optional[_Iterable[_Union[IterationRecord, _Mapping]]] = ..., current_iteration: _Optional[int] = ...) -> None: ...

class ExportRequest(_message.Message):
    __slots__ = ("session_id", "format")
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    FORMAT_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    format: str
    def __init__(self, session_id: _Optional[str] = ..., format: _Optional[str] = ...) -> None: ...

class ExportResponse(_message.Message):
    __slots__ = ("mesh", "model_id")
    MESH_FIELD_NUMBER: _ClassVar[int]
    MODEL_ID_FIELD_NUMBER: _ClassVar[int]
    mesh: _common_pb2.Mesh
    model_id: str
    def __init__(self, mesh: _Optional[_Union[_common_pb2.Mesh, _Mapping]] = ..., model_id: _Optional[str] = ...) -> None: ...

class DeleteSessionRequest(_message.Message):
    __slots__ = ("session_id",)
    SESSION_ID_FIELD_NUMBER: _ClassVar[int]
    session_id: str
    def __init__(self, session_id: _Optional[str] = ...) -> None: ...

class DeleteSessionResponse(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...
