"""glTF 2.0 (.gltf with its .bin and images, and .glb): the reader and the companion files a model names
(`read`), the writers (`write`); each registers itself on import."""

from . import read, write  # noqa: F401
