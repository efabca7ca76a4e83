"""Renderers sharing their thread's GL context draw what ``mujoco.Renderer`` draws, and survive each other."""

from __future__ import annotations

import threading

import mujoco
import numpy as np
import pytest

from rebot_lerobot.twin.renderer import SharedContextRenderer, make_renderer, shares_contexts, thread_context

pytestmark = pytest.mark.skipif(not shares_contexts(), reason="contexts are shared with MUJOCO_GL=egl only")


def _model(colour: str, texture: bool = False) -> mujoco.MjModel:
    material = ""
    if texture:
        material = """<asset><texture name="grid" type="2d" builtin="checker" width="256" height="256"
            rgb1="0.2 0.3 0.4" rgb2="0.8 0.7 0.1"/><material name="grid" texture="grid" texrepeat="4 4"/></asset>"""
    geom_material = 'material="grid"' if texture else f'rgba="{colour} 1"'
    return mujoco.MjModel.from_xml_string(f"""
    <mujoco>{material}
      <worldbody>
        <light pos="0.3 -0.2 1.5" dir="-0.2 0.1 -1"/>
        <camera name="cam" pos="0.6 -0.6 0.5" xyaxes="1 1 0 -0.3 0.3 0.9"/>
        <geom type="plane" size="1 1 0.01" rgba="0.5 0.5 0.5 1"/>
        <geom type="box" size="0.08 0.05 0.1" pos="0 0 0.1" euler="0 0 30" {geom_material}/>
        <geom type="sphere" size="0.05" pos="0.15 0.1 0.05" rgba="{colour} 1"/>
      </worldbody>
    </mujoco>""")


def _draw(renderer: mujoco.Renderer, model: mujoco.MjModel) -> dict[str, np.ndarray]:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer.update_scene(data, camera="cam")
    out = {"rgb": renderer.render().copy()}
    renderer.enable_depth_rendering()
    out["depth"] = renderer.render().copy()
    renderer.disable_depth_rendering()
    renderer.enable_segmentation_rendering()
    out["segmentation"] = renderer.render().copy()
    renderer.disable_segmentation_rendering()
    return out


def _own_context_frames(model: mujoco.MjModel) -> dict[str, np.ndarray]:
    with mujoco.Renderer(model, 96, 128) as renderer:
        return _draw(renderer, model)


def test_shared_renderers_draw_what_a_renderer_of_its_own_draws() -> None:
    models = [_model("0.9 0.1 0.1"), _model("0.1 0.8 0.2", texture=True)]
    expected = [_own_context_frames(m) for m in models]
    renderers = [make_renderer(m, 96, 128) for m in models]
    assert all(isinstance(r, SharedContextRenderer) for r in renderers)
    assert renderers[0]._gl_context is renderers[1]._gl_context is thread_context()
    for renderer, model, frames in zip(renderers, models, expected, strict=True):
        drawn = _draw(renderer, model)
        for kind in ("rgb", "depth", "segmentation"):
            np.testing.assert_array_equal(drawn[kind], frames[kind], err_msg=kind)
    assert drawn["rgb"].std() > 10  # a scene, not a blank frame
    for renderer in renderers:
        renderer.close()


def test_closing_one_renderer_leaves_the_context_to_the_others() -> None:
    # mujoco.Renderer.close destroys its context: a shared renderer that did would break every other one, and the
    # next MjrContext made on the thread fails ("Default framebuffer is not complete").
    first_model, second_model = _model("0.9 0.1 0.1"), _model("0.2 0.2 0.9", texture=True)
    first = make_renderer(first_model, 96, 128)
    second = make_renderer(second_model, 96, 128)
    first.close()
    first.close()  # twice is harmless, as for mujoco.Renderer
    expected = _own_context_frames(second_model)
    np.testing.assert_array_equal(_draw(second, second_model)["rgb"], expected["rgb"])
    del first  # the garbage collector's close as well
    third = make_renderer(first_model, 96, 128)
    np.testing.assert_array_equal(_draw(third, first_model)["rgb"], _own_context_frames(first_model)["rgb"])
    second.close()
    third.close()


def test_each_thread_draws_in_its_own_context() -> None:
    model = _model("0.7 0.6 0.1")
    expected = _own_context_frames(model)
    results: dict[str, object] = {}

    def work() -> None:
        renderer = make_renderer(model, 96, 128)
        results["context"] = renderer._gl_context
        results["rgb"] = _draw(renderer, model)["rgb"]
        renderer.close()

    thread = threading.Thread(target=work)
    thread.start()
    thread.join()
    assert results["context"] is not thread_context()
    np.testing.assert_array_equal(results["rgb"], expected["rgb"])


def test_a_frame_larger_than_the_offscreen_buffer_is_refused() -> None:
    model = _model("0.5 0.5 0.5")
    with pytest.raises(ValueError, match="offscreen buffer"):
        make_renderer(model, model.vis.global_.offheight + 1, 64)


def test_other_backends_keep_a_context_per_renderer(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")  # read per call; the renderer made is still EGL's, as imported
    assert not shares_contexts()
    renderer = make_renderer(_model("0.5 0.5 0.5"), 96, 128)
    assert type(renderer) is mujoco.Renderer
    renderer.close()
