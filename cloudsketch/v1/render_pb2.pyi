from cloudsketch.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class LineMode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    LINE_MODE_UNSPECIFIED: _ClassVar[LineMode]
    LINE_MODE_CONTOURS_CREASES: _ClassVar[LineMode]
    LINE_MODE_SILHOUETTE: _ClassVar[LineMode]
LINE_MODE_UNSPECIFIED: LineMode
LINE_MODE_CONTOURS_CREASES: LineMode
LINE_MODE_SILHOUETTE: LineMode

class RenderViewsRequest(_message.Message):
    __slots__ = ("model", "cameras", "view_set", "pose", "line_mode", "skip_shaded", "width", "height")
    MODEL_FIELD_NUMBER: _ClassVar[int]
    CAMERAS_FIELD_NUMBER: _ClassVar[int]
    VIEW_SET_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    LINE_MODE_FIELD_NUMBER: _ClassVar[int]
    SKIP_SHADED_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    model: _common_pb2.ModelRef
    cameras: _containers.RepeatedCompositeFieldContainer[_common_pb2.Camera]
    view_set: str
    pose: _common_pb2.Matrix4
    line_mode: LineMode
    skip_shaded: bool
    width: int
    height: int
    def __init__(self, model: _Optional[_Union[_common_pb2.ModelRef, _Mapping]] = ..., cameras: _Optional[_Iterable[_Union[_common_pb2.Camera, _Mapping]]] = ..., view_set: _Optional[str] = ..., pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., line_mode: _Optional[_Union[LineMode, str]] = ..., skip_shaded: _Optional[bool] = ..., width: _Optional[int] = ..., height: _Optional[int] = ...) -> None: ...

class RenderedView(_message.Message):
    __slots__ = ("camera", "shaded", "line_drawing", "direction")
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    SHADED_FIELD_NUMBER: _ClassVar[int]
    LINE_DRAWING_FIELD_NUMBER: _ClassVar[int]
    DIRECTION_FIELD_NUMBER: _ClassVar[int]
    camera: _common_pb2.Camera
    shaded: _common_pb2.Image
    line_drawing: _common_pb2.Image
    direction: _common_pb2.Vec3
    def __init__(self, camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ..., shaded: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., line_drawing: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., direction: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ...) -> None: ...

class RenderViewsResponse(_message.Message):
    __slots__ = ("views",)
    VIEWS_FIELD_NUMBER: _ClassVar[int]
    views: _containers.RepeatedCompositeFieldContainer[RenderedView]
    def __init__(self, views: _Optional[_Iterable[_Union[RenderedView, _Mapping]]] = ...) -> None: ...

class ExtractContoursRequest(_message.Message):
    __slots__ = ("model", "pose", "camera", "median_ksize", "threshold", "line_width")
    MODEL_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    MEDIAN_KSIZE_FIELD_NUMBER: _ClassVar[int]
    THRESHOLD_FIELD_NUMBER: _ClassVar[int]
    LINE_WIDTH_FIELD_NUMBER: _ClassVar[int]
    model: _common_pb2.ModelRef
    pose: _common_pb2.Matrix4
    camera: _common_pb2.Camera
    median_ksize: int
    threshold: int
    line_width: int
    def __init__(self, model: _Optional[_Union[_common_pb2.ModelRef, _Mapping]] = ..., pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ..., median_ksize: _Optional[int] = ..., threshold: _Optional[int] = ..., line_width: _Optional[int] = ...) -> None: ...

class ExtractContoursResponse(_message.Message):
    __slots__ = ("image", "strokes")
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    STROKES_FIELD_NUMBER: _ClassVar[int]
    image: _common_pb2.Image
    strokes: _common_pb2.Strokes
    def __init__(self, image: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., strokes: _Optional[_Union[_common_pb2.Strokes, _Mapping]] = ...) -> None: ...

class RenderOverlayRequest(_message.Message):
    __slots__ = ("cloud", "normalize_cloud", "model", "pose", "camera")
    CLOUD_FIELD_NUMBER: _ClassVar[int]
    NORMALIZE_CLOUD_FIELD_NUMBER: _ClassVar[int]
    MODEL_FIELD_NUMBER: _ClassVar[int]
    POSE_FIELD_NUMBER: _ClassVar[int]
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    cloud: _common_pb2.PointCloud
    normalize_cloud: bool
    model: _common_pb2.ModelRef
    pose: _common_pb2.Matrix4
    camera: _common_pb2.Camera
    def __init__(self, cloud: _Optional[_Union[_common_pb2.PointCloud, _Mapping]] = ..., normalize_cloud: _Optional[bool] = ..., model: _Optional[_Union[_common_pb2.ModelRef, _Mapping]] = ..., pose: _Optional[_Union[_common_pb2.Matrix4, _Mapping]] = ..., camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ...) -> None: ...

class RenderOverlayResponse(_message.Message):
    __slots__ = ("image",)
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    image: _common_pb2.Image
    def __init__(self, image: _Optional[_Union[_common_pb2.Image, _Mapping]] = ...) -> None: ...

class GetViewSetRequest(_message.Message):
    __slots__ = ("name",)
    NAME_FIELD_NUMBER: _ClassVar[int]
    name: str
    def __init__(self, name: _Optional[str] = ...) -> None: ...

class ViewSet(_message.Message):
    __slots__ = ("name", "directions")
    NAME_FIELD_NUMBER: _ClassVar[int]
    DIRECTIONS_FIELD_NUMBER: _ClassVar[int]
    name: str
    directions: _containers.RepeatedCompositeFieldContainer[_common_pb2.Vec3]
    def __init__(self, name: _Optional[str] = ..., directions: _Optional[_Iterable[_Union[_common_pb2.Vec3, _Mapping]]] = ...) -> None: ...

class DescribeModelsRequest(_message.Message):
    __slots__ = ("models", "view_set", "line_mode", "width", "height", "descriptor", "descriptor_params_json")
    MODELS_FIELD_NUMBER: _ClassVar[int]
    VIEW_SET_FIELD_NUMBER: _ClassVar[int]
    LINE_MODE_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTOR_FIELD_NUMBER: _ClassVar[int]
    DESCRIPTOR_PARAMS_JSON_FIELD_NUMBER: _ClassVar[int]
    models: _containers.RepeatedCompositeFieldContainer[_common_pb2.ModelRef]
    view_set: str
    line_mode: LineMode
    width: int
    height: int
    descriptor: str
    descriptor_params_json: str
    def __init__(self, models: _Optional[_Iterable[_Union[_common_pb2.ModelRef, _Mapping]]] = ..., view_set: _Optional[str] = ..., line_mode: _Optional[_Union[LineMode, str]] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., descriptor: _Optional[str] = ..., descriptor_params_json: _Optional[str] = ...) -> None: ...

class Array(_message.Message):
    __slots__ = ("dtype", "shape", "data")
    DTYPE_FIELD_NUMBER: _ClassVar[int]
    SHAPE_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    dtype: str
    shape: _containers.RepeatedScalarFieldContainer[int]
    data: bytes
    def __init__(self, dtype: _Optional[str] = ..., shape: _Optional[_Iterable[int]] = ..., data: _Optional[bytes] = ...) -> None: ...

class ViewInput(_message.Message):
    __slots__ = ("parts", "is_tuple")
    PARTS_FIELD_NUMBER: _ClassVar[int]
    IS_TUPLE_FIELD_NUMBER: _ClassVar[int]
    parts: _containers.RepeatedCompositeFieldContainer[Array]
    is_tuple: bool
    def __init__(self, parts: _Optional[_Iterable[_Union[Array, _Mapping]]] = ..., is_tuple: _Optional[bool] = ...) -> None: ...

class DescribedModel(_message.Message):
    __slots__ = ("name", "views", "draw_seconds", "describe_seconds", "thumbnails")
    NAME_FIELD_NUMBER: _ClassVar[int]
    VIEWS_FIELD_NUMBER: _ClassVar[int]
    DRAW_SECONDS_FIELD_NUMBER: _ClassVar[int]
    DESCRIBE_SECONDS_FIELD_NUMBER: _ClassVar[int]
    THUMBNAILS_FIELD_NUMBER: _ClassVar[int]
    name: str
    views: _containers.RepeatedCompositeFieldContainer[ViewInput]
    draw_seconds: float
    describe_seconds: float
    thumbnails: _containers.RepeatedScalarFieldContainer[bytes]
    def __init__(self, name: _Optional[str] = ..., views: _Optional[_Iterable[_Union[ViewInput, _Mapping]]] = ..., draw_seconds: _Optional[float] = ..., describe_seconds: _Optional[float] = ..., thumbnails: _Optional[_Iterable[bytes]] = ...) -> None: ...

class DescribeModelsResponse(_message.Message):
    __slots__ = ("models", "directions")
    MODELS_FIELD_NUMBER: _ClassVar[int]
    DIRECTIONS_FIELD_NUMBER: _ClassVar[int]
    models: _containers.RepeatedCompositeFieldContainer[DescribedModel]
    directions: _containers.RepeatedCompositeFieldContainer[_common_pb2.Vec3]
    def __init__(self, models: _Optional[_Iterable[_Union[DescribedModel, _Mapping]]] = ..., directions: _Optional[_Iterable[_Union[_common_pb2.Vec3, _Mapping]]] = ...) -> None: ...
