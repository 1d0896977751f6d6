"""services.render.egl_device: a GPU's EGL device is chosen over Mesa's software one."""

from __future__ import annotations

import pytest

from services.render import egl_device

NVIDIA = "EGL_NV_device_cuda EGL_EXT_device_drm EGL_EXT_device_drm_render_node"
MESA_SOFTWARE = "EGL_MESA_device_software EGL_EXT_device_drm_render_node"


@pytest.mark.parametrize(
    ("devices", "chosen"),
    [
        ([MESA_SOFTWARE, NVIDIA], 1),  # Mesa listed first: the GPU still renders
        ([NVIDIA, MESA_SOFTWARE], 0),
        ([MESA_SOFTWARE], 0),  # no GPU: the software device
        ([], 0),
    ],
)
def test_the_first_device_that_is_not_software_is_chosen(devices, chosen):
    assert egl_device.first_hardware(devices) == chosen


def test_egl_device_id_set_by_the_user_is_kept(monkeypatch):
    monkeypatch.setenv("EGL_DEVICE_ID", "3")
    monkeypatch.setattr(egl_device, "device_extensions", lambda: pytest.fail("devices listed"))
    egl_device.choose_egl_device()
    assert egl_device.os.environ["EGL_DEVICE_ID"] == "3"


def test_the_gpu_is_chosen_from_the_listed_devices(monkeypatch):
    monkeypatch.setenv("EGL_DEVICE_ID", "unset")  # recorded, so the test's choice is undone after it
    monkeypatch.delenv("EGL_DEVICE_ID")
    monkeypatch.setattr(egl_device, "device_extensions", lambda: [MESA_SOFTWARE, NVIDIA])
    egl_device.choose_egl_device()
    assert egl_device.os.environ["EGL_DEVICE_ID"] == "1"
