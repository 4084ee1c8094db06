"""``hide_emitters`` (Mitsuba's integrator option): the camera's own segment sees no emitter, and
everything else is the same render. Checked pixel by pixel against the same render (same seed,
the same paths) with the emitters shown: pixels that see a black emitter or the sky directly are
0, the others are bit for bit equal; in the scene format, Mitsuba XML and photon mapping."""

from __future__ import annotations

import numpy as np
import pytest

import jaxpt
from jaxpt.formats.mitsuba_xml import mitsuba_xml_to_dict
from jaxpt.scene import scene_from_dict

from .conftest import CORNELL

SCENE = {
    "camera": {"eye": [0, 0, 4], "target": [0, 0, 0], "up": [0, 1, 0], "fov": 50, "width": 12, "height": 12},
    "materials": {"floor": [0.6, 0.6, 0.6], "lamp": [0.0, 0.0, 0.0]},
    "meshes": [
        {"shape": "rectangle", "material": "floor"},  # [-1, 1]^2 at z = 0, facing the camera
        {"shape": "rectangle", "material": "lamp", "emission": [3.0, 2.0, 1.0],  # a black lamp in front
         "to_world": [{"scale": [0.3, 0.3, 1.0]}, {"translate": [0.4, 0.4, 1.0]}]},
    ],
    "environment": {"type": "constant", "radiance": [0.5, 0.5, 0.5]},
}


# path and nee share mis's weights; photon mapping (30 s in the suite) runs with -m heavy
@pytest.mark.parametrize("integrator", ["mis", pytest.param("sppm", marks=pytest.mark.heavy)])
def test_hidden_emitters_change_only_what_the_camera_sees_of_them(integrator):
    """shown - hidden = what the camera sees of the emitters directly, which is the render at
    max_depth 1 (the same seed: the same camera rays); and that is the lamp and the sky."""
    def scene(**integ):
        return scene_from_dict({**SCENE, "integrator": {"type": integrator, "max_depth": 4, **integ}}, CORNELL, "s")

    shown, hidden = scene(), scene(hide_emitters=True)
    assert hidden.options.hide_emitters and not shown.options.hide_emitters
    a = np.asarray(jaxpt.render(shown, 16, 3, progress=False), np.float64)
    b = np.asarray(jaxpt.render(hidden, 16, 3, progress=False), np.float64)
    seen = np.asarray(jaxpt.render(scene(max_depth=1), 16, 3, progress=False), np.float64)
    np.testing.assert_allclose(a - b, seen, rtol=1e-5, atol=1e-6)
    sky = np.all(seen == 0.5, axis=-1)
    lamp = np.all(np.abs(seen - [3.0, 2.0, 1.0]) < 1e-6, axis=-1)
    assert sky.sum() > 10 and lamp.sum() >= 1, (sky.sum(), lamp.sum())
    np.testing.assert_array_equal(b[sky | lamp], 0.0)  # the black lamp and the sky, hidden
    floor = np.all(seen == 0.0, axis=-1)
    assert floor.sum() > 10 and np.all(b[floor] > 0) and np.all(b[floor] == a[floor])  # still lit


def test_mitsuba_xml_hide_emitters(tmp_path):
    path = tmp_path / "s.xml"
    path.write_text("""<scene version="3.0.0">
<integrator type="path"><boolean name="hide_emitters" value="true"/></integrator>
<sensor type="perspective"><film type="hdrfilm"><integer name="width" value="4"/><integer name="height" value="4"/>
<rfilter type="box"/></film></sensor>
<shape type="rectangle"/>
</scene>""")
    data, _ = mitsuba_xml_to_dict(path)
    assert data["integrator"]["hide_emitters"] is True
    with pytest.raises(jaxpt.SceneError, match="hide_emitters: expected true or false"):
        scene_from_dict({**SCENE, "integrator": {"hide_emitters": "yes"}}, CORNELL, "s.json")
