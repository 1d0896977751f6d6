from cloudsketch.v1 import common_pb2 as _common_pb2
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class AlignParameters(_message.Message):
    __slots__ = ("control_points", "max_iterations", "max_correspondence_distance", "method", "estimate_scale", "seed", "fit_error_samples")
    CONTROL_POINTS_FIELD_NUMBER: _ClassVar[int]
    MAX_ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    MAX_CORRESPONDENCE_DISTANCE_FIELD_NUMBER: _ClassVar[int]
    METHOD_FIELD_NUMBER: _ClassVar[int]
    ESTIMATE_SCALE_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    FIT_ERROR_SAMPLES_FIELD_NUMBER: _ClassVar[int]
    control_points: int
    max_iterations: int
    max_correspondence_distance: float
    method: str
    estimate_scale: bool
    seed: int
    fit_error_samples: int
    def __init__(self, control_points: _Optional[int] = ..., max_iterations: _Optional[int] = ..., max_correspondence_distance: _Optional[float] = ..., method: _Optional[str] = ..., estimate_scale: _Optional[bool] = ..., seed: _Optional[int] = ..., fit_error_samples: _Optional[int] = ...) -> None: ...

class ViewCorrespondence(_message.Message):
    __slots__ = ("matched_view_direction", "sketch_camera", "matched_view_up")
    MATCHED_VIEW_DIRECTION_FIELD_NUMBER: _ClassVar[int]
    SKETCH_CAMERA_FIELD_NUMBER: _ClassVar[int]
    MATCHED_VIEW_UP_FIELD_NUMBER: _ClassVar[int]
    matched_view_direction: _common_pb2.Vec3
    sketch_camera: _common_pb2.Camera
    matched_view_up: _common_pb2.Vec3
    def __init__(self, matched_view_direction: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., sketch_camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ..., matched_view_up: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ...) -> None: ...

class AlignRequest(_message.Message):
    __slots__ = ("cloud", "normalize_cloud", "model", "initial_pose", "from_view", "params")
    CLOUD_FIELD_NUMBER: _ClassVar[int]
    NORMALIZE_CLOUD_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    INITIAL_POSE_FIELD_NUMBER: _ClassVar[int]
    FROM_VIEW_FIELD_NUMBER: _ClassVar[int]
    PARAMS_FIELD_NUMBER: _ClassVar[int]
    cloud: _common_pb2.PointCloud
    normalize_cloud: bool
    model: _common_pb2.ModelRef
    initial_pose: _common_pb2.Matrix4
    from_view: ViewCorrespondence
    params: AlignParameters
    def __init__(self, cloud: _Optional[_Union[_common_pb2.PointCloud, _Mapping]] = ..., normalize_cloud: _Optional[bool] = ..., model: _Optional[_Union[_common_pb2.ModelRef, _Mapping]] = ..., initial_pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., from_view: _Optional[_Union[ViewCorrespondence, _Mapping]] = ..., params: _Optional[_Union[AlignParameters, _Mapping]] = ...) -> None: ...

class AlignResponse(_message.Message):
    __slots__ = ("pose", "fitness", "inlier_rmse", "iterations", "seconds", "initial_pose", "fit_error")
    POSE_FIELD_NUMBER: _ClassVar[int]
    FITNESS_FIELD_NUMBER: _ClassVar[int]
    INLIER_RMSE_FIELD_NUMBER: _ClassVar[int]
    ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    SECONDS_FIELD_NUMBER: _ClassVar[int]
    INITIAL_POSE_FIELD_NUMBER: _ClassVar[int]
    FIT_ERROR_FIELD_NUMBER: _ClassVar[int]
    pose: _common_pb2.Matrix4
    fitness: float
    inlier_rmse: float
    iterations: int
    seconds: float
    initial_pose: _common_pb2.Matrix4
    fit_error: float
    def __init__(self, pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., fitness: _Optional[float] = ..., inlier_rmse: _Optional[float] = ..., iterations: _Optional[int] = ..., seconds: _Optional[float] = ..., initial_pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., fit_error: _Optional[float] = ...) -> None: ...
