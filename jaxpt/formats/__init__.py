"""Importers of other scene formats. Importing this package registers each importer's file suffixes
with :func:`jaxpt.scene.register_format`, which is how :func:`jaxpt.load_scene` finds them."""

from jaxpt.formats import gltf, mitsuba_xml  # noqa: F401  (each registers its suffixes)
