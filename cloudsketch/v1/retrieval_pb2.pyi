from cloudsketch.v1 import common_pb2 as _common_pb2
from google.protobuf.internal import containers as _containers
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class SearchRequest(_message.Message):
    __slots__ = ("sketch", "k", "category", "with_thumbnails")
    SKETCH_FIELD_NUMBER: _ClassVar[int]
    K_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    WITH_THUMBNAILS_FIELD_NUMBER: _ClassVar[int]
    sketch: _common_pb2.Image
    k: int
    category: str
    with_thumbnails: bool
    def __init__(self, sketch: _Optional[_Union[_common_pb2.Image, _Mapping]] = ..., k: _Optional[int] = ..., category: _Optional[str] = ..., with_thumbnails: _Optional[bool] = ...) -> None: ...

class Hit(_message.Message):
    __slots__ = ("model_id", "category", "score", "view_index", "view_direction", "view_camera", "roll_deg", "thumbnail")
    MODEL_ID_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    VIEW_INDEX_FIELD_NUMBER: _ClassVar[int]
    VIEW_DIRECTION_FIELD_NUMBER: _ClassVar[int]
    VIEW_CAMERA_FIELD_NUMBER: _ClassVar[int]
    ROLL_DEG_FIELD_NUMBER: _ClassVar[int]
    THUMBNAIL_FIELD_NUMBER: _ClassVar[int]
    model_id: str
    category: str
    score: float
    view_index: int
    view_direction: _common_pb2.Vec3
    view_camera: _common_pb2.Camera
    roll_deg: float
    thumbnail: _common_pb2.Image
    def __init__(self, model_id: _Optional[str] = ..., category: _Optional[str] = ..., score: _Optional[float] = ..., view_index: _Optional[int] = ..., view_direction: _Optional[_Union[_common_pb2.Vec3, _Mapping]] = ..., view_camera: _Optional[_Union[_common_pb2.Camera, _Mapping]] = ..., roll_deg: _Optional[float] = ..., thumbnail: _Optional[_Union[_common_pb2.Image, _Mapping]] = ...) -> None: ...

class SearchResponse(_message.Message):
    __slots__ = ("hits",)
    HITS_FIELD_NUMBER: _ClassVar[int]
    hits: _containers.RepeatedCompositeFieldContainer[Hit]
    def __init__(self, hits: _Optional[_Iterable[_Union[Hit, _Mapping]]] = ...) -> None: ...

class NewModel(_message.Message):
    __slots__ = ("category", "name", "mesh")
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    MESH_FIELD_NUMBER: _ClassVar[int]
    category: str
    name: str
    mesh: _common_pb2.Mesh
    def __init__(self, category: _Optional[str] = ..., name: _Optional[str] = ..., mesh: _Optional[_Union[_common_pb2.Mesh, _Mapping]] = ...) -> None: ...

class AddModelsRequest(_message.Message):
    __slots__ = ("models",)
    MODELS_FIELD_NUMBER: _ClassVar[int]
    models: _containers.RepeatedCompositeFieldContainer[NewModel]
    def __init__(self, models: _Optional[_Iterable[_Union[NewModel, _Mapping]]] = ...) -> None: ...

class AddModelsResponse(_message.Message):
    __slots__ = ("model_ids", "total_models")
    MODEL_IDS_FIELD_NUMBER: _ClassVar[int]
    TOTAL_MODELS_FIELD_NUMBER: _ClassVar[int]
    model_ids: _containers.RepeatedScalarFieldContainer[str]
    total_models: int
    def __init__(self, model_ids: _Optional[_Iterable[str]] = ..., total_models: _Optional[int] = ...) -> None: ...

class GetIndexInfoRequest(_message.Message):
    __slots__ = ()
    def __init__(self) -> None: ...

class IndexInfo(_message.Message):
    __slots__ = ("descriptor", "backend", "view_set", "models", "views", "categories", "created", "category_turns", "category_offsets")
    class CategoryOffsetsEntry(_message.Message):
        __slots__ = ("key", "value")
        KEY_FIELD_NUMBER: _ClassVar[int]
        VALUE_FIELD_NUMBER: _ClassVar[int]
        key: str
        value: float
        def __init__(self, key: _Optional[str] = ..., value: _Optional[float] = ...) -> None: ...
    DESCRIPTOR_FIELD_NUMBER: _ClassVar[int]
    BACKEND_FIELD_NUMBER: _ClassVar[int]
    VIEW_SET_FIELD_NUMBER: _ClassVar[int]
    MODELS_FIELD_NUMBER: _ClassVar[int]
    VIEWS_FIELD_NUMBER: _ClassVar[int]
    CATEGORIES_FIELD_NUMBER: _ClassVar[int]
    CREATED_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_TURNS_FIELD_NUMBER: _ClassVar[int]
    CATEGORY_OFFSETS_FIELD_NUMBER: _ClassVar[int]
    descriptor: str
    backend: str
    view_set: str
    models: int
    views: int
    categories: _containers.RepeatedScalarFieldContainer[str]
    created: str
    category_turns: _containers.RepeatedCompositeFieldContainer[CategoryTurns]
    category_offsets: _containers.ScalarMap[str, float]
    def __init__(self, descriptor: _Optional[str] = ..., backend: _Optional[str] = ..., view_set: _Optional[str] = ..., models: _Optional[int] = ..., views: _Optional[int] = ..., categories: _Optional[_Iterable[str]] = ..., created: _Optional[str] = ..., category_turns: _Optional[_Iterable[_Union[CategoryTurns, _Mapping]]] = ..., category_offsets: _Optional[_Mapping[str, float]] = ...) -> None: ...

class CategoryTurns(_message.Message):
    __slots__ = ("category", "degrees")
    CATEGORY_FIELD_NUMBER: _ClassVar[int]
    DEGREES_FIELD_NUMBER: _ClassVar[int]
    category: str
    degrees: _containers.RepeatedScalarFieldContainer[int]
    def __init__(self, category: _Optional[str] = ..., degrees: _Optional[_Iterable[int]] = ...) -> None: ...
