"""GET /api/submissions/{id}/scenes/{scene}/probe: one pixel of a visible scene, the reference's and the student's
value and the float64 oracle's lighting there; access as for the images; never a hidden scene (issue 16)."""

from __future__ import annotations

from .._server import new_student, submit, wait_done


def test_a_probe_answers_with_both_values_and_the_oracle_lighting_of_a_visible_pixel(server, unique):
    student = server.client(new_student(server, unique()))
    detail = wait_done(student, submit(student, "diffuse", "light-direction-reversed", profile="uniforms"))
    scene = next(s for s in detail["result"]["scenes"] if s["visibility"] == "visible")
    url = f"/api/submissions/{detail['id']}/scenes/{scene['name']}/probe"
    # the centre of the image lies on a sphere in every diffuse scene
    r = student.get(url, params={"x": 180, "y": 80})
    assert r.status_code == 200, r.text
    body = r.json()
    assert (body["x"], body["y"], body["scene"]) == (180, 80, scene["name"])
    surface = body["surface"]
    assert surface is not None and len(surface["lights"]) >= 1
    light = surface["lights"][0]
    assert {"L", "N_dot_L", "attenuation", "spot_factor", "diffuse"} <= set(light)
    # the reference PNG shows the oracle's value (8-bit), the student's is lit from the other side
    assert max(abs(a - b) for a, b in zip(body["reference"], surface["colour"], strict=True)) <= 1 / 255 + 1e-6
    if light["N_dot_L"] > 0.05:
        assert sum(body["student"]) < sum(body["reference"])
    # a background pixel has no surface; a pixel outside the image is a 422 naming the coordinate
    corner = student.get(url, params={"x": 0, "y": 0}).json()
    assert corner["surface"] is None
    r = student.get(url, params={"x": 5000, "y": 0})
    assert r.status_code == 422 and r.json()["field"] == "x"
    # another student cannot probe it; nobody without a token can
    other = server.client(new_student(server, unique()))
    assert other.get(url, params={"x": 180, "y": 80}).status_code == 404
    assert server.client().get(url, params={"x": 180, "y": 80}).status_code == 401
