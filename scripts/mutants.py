"""Mutation check: put known bugs back, one at a time, and watch the tests catch each.

Each mutant is a textual patch (one exact, unique snippet replaced) applied in a
scratch copy of the repository's tracked files under /tmp, never in the
worktree. The tests that must catch it run there (``PYTHONPATH`` = the copy, so
worker and API subprocesses import the mutant too); the mutant is caught when
every one of those tests fails. Before the mutants, the same tests run once on
the unmutated copy and must pass, or a "caught" would mean nothing.

    python3 scripts/mutants.py                 # all mutants (about 15 min on 2 busy cores)
    python3 scripts/mutants.py --list
    python3 scripts/mutants.py -k chunk -k refraction
    python3 scripts/mutants.py --json docs/reliability/mutants.json

Exits 1 when a mutant is missed (or the baseline fails). Not part of the test command.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


@dataclass(frozen=True)
class Mutant:
    name: str
    path: str
    old: str
    new: str
    tests: tuple[str, ...]
    """Test node ids that must each fail with the mutant in place."""
    why: str
    also: tuple[tuple[str, str, str], ...] = ()
    """More (path, old, new) patches of the same mutant: a bug with two guards against it."""

    def patches(self) -> list[tuple[str, str, str]]:
        return [(self.path, self.old, self.new), *self.also]


MUTANTS = [
    Mutant("frame-recorded-twice-counts-twice", "shadowgt/queue.py",
           "  was = string.byte(prev, 1)\n", "",
           ("tests/test_queue_scripts.py::test_a_frame_reported_twice_counts_once",
            "tests/test_queue_scripts.py::test_a_retried_frame_moves_between_counters"),
           "_RECORD_FRAME forgets the frame's previous status: every report counts"),
    Mutant("chunk-ended-twice-counts-twice", "shadowgt/queue.py",
           "if redis.call('SADD', KEYS[2], ARGV[1]) == 0 then return 0 end",
           "redis.call('SADD', KEYS[2], ARGV[1])",
           ("tests/test_queue_scripts.py::test_a_chunk_ended_twice_does_not_end_the_job_early",),
           "chunk_ended without its exactly-once guard: a repeat can end the job early"),
    Mutant("lit-by-geometric-elevation", "shadowgt/plan.py",
           "return sun_direction_enu(self.sun_azimuth_scene_deg, self.sun_apparent_elevation_deg)",
           "return sun_direction_enu(self.sun_azimuth_scene_deg, self.sun_elevation_deg)",
           ("tests/test_accuracy.py::test_a_sun_lifted_above_the_horizon_by_refraction_lights_the_scene",),
           "lighting uses the geometric elevation instead of the apparent one"),
    Mutant("sun-up-by-geometric-elevation", "shadowgt/plan.py",
           "return self.sun_apparent_elevation_deg > 0.0", "return self.sun_elevation_deg > 0.0",
           ("tests/test_accuracy.py::test_a_sun_lifted_above_the_horizon_by_refraction_lights_the_scene",
            "tests/test_plan.py::test_skip_night_uses_apparent_elevation"),
           "day and night decided by the geometric elevation"),
    Mutant("magnetic-declination-sign", "shadowgt/plan.py",
           "sun_azimuth_scene_deg=np.mod(sun.azimuth_deg - decl, 360.0)",
           "sun_azimuth_scene_deg=np.mod(sun.azimuth_deg + decl, 360.0)",
           ("tests/test_plan.py::test_magnetic_north_turns_the_scene_azimuth",),
           "the scene azimuth turned the wrong way for magnetic north"),
    Mutant("mask-grown-one-pixel", "shadowgt/mask.py",
           "    return (g > 0.5) & (r < 0.5) & (b > 0.5)\n",
           "    m = (g > 0.5) & (r < 0.5) & (b > 0.5)\n    return m | np.roll(m, 1, axis=-1)\n",
           ("tests/test_accuracy.py::test_tall_tower_far_away",
            "tests/test_accuracy.py::test_mask_matches_analytic_shadow[box-oblique-exact]",
            "tests/test_scene.py::test_cone_with_equal_radii_is_the_cylinder"),
           "the exact mask grown by one pixel to the right (IoU alone let some of these pass)"),
    Mutant("sphere-2-percent-larger", "shadowgt/scene.py",
           '_fill("sphere", x=p[0], y=p[1], z=p[2], radius=tf.length(obj.radius_m)',
           '_fill("sphere", x=p[0], y=p[1], z=p[2], radius=1.02 * tf.length(obj.radius_m)',
           ("tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[sphere_floating]",
            "tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[sphere_on_ground]"),
           "a sphere's radius off by 2 %"),
    Mutant("cone-top-radius-ignored", "shadowgt/scene.py",
           "radius1=tf.length(r1)", "radius1=tf.length(0.0)",
           ("tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[cone_truncated]",
            "tests/test_scene.py::test_cone_with_equal_radii_is_the_cylinder"),
           "a truncated cone rendered as a full cone"),
    Mutant("ellipsoid-crown-squashed", "shadowgt/scene.py",
           "tf.length(obj.crown_height_m / 2.0)", "tf.length(obj.crown_height_m / 2.4)",
           ("tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[tree_ellipsoid]",),
           "the ellipsoid crown 17 % too short"),
    Mutant("cone-crown-sunk", "shadowgt/scene.py",
           'crown = Cone(type="cone", base_m=[b[0], b[1], trunk_top]',
           'crown = Cone(type="cone", base_m=[b[0], b[1], trunk_top - 0.1 * obj.trunk_height_m]',
           ("tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[tree_cone]",),
           "the cone crown starts 10 % of the trunk too low"),
    Mutant("prism-drops-a-vertex", "shadowgt/scene.py",
           "closed = np.vstack([r, r[:1]])", "closed = np.vstack([r[:-1], r[:1]])",
           ("tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[prism_concave]",
            "tests/test_scene.py::test_every_object_type_casts_its_analytic_shadow[prism_notched]",
            "tests/test_scene.py::test_prism_matches_the_box_with_its_footprint"),
           "a prism's footprint loses its last vertex"),
    Mutant("no-frame-by-frame-retry", "shadowgt/pipeline.py",
           "            if len(indices) > 1:\n", "            if False:\n",
           ("tests/test_faults.py::test_povray_that_writes_garbage_or_crashes_is_retried_then_the_frame_fails",),
           "a failed batch is not retried frame by frame: one crash fails all its frames"),
    Mutant("povray-timeout-kills-the-shell-only", "shadowgt/povray.py",
           "os.killpg(proc.pid, signal.SIGKILL)", "proc.kill()",
           ("tests/test_service.py::test_a_hanging_povray_is_killed_by_its_timeout",),
           "a timed-out POV-Ray's process group survives it"),
    Mutant("archive-held-in-memory", "shadowgt/store.py",
           '            if sink.chunks:\n                yield b"".join(sink.chunks)\n                sink.chunks.clear()\n', "",
           ("tests/test_service.py::test_archive_is_streamed_with_flat_memory",),
           "the zip is yielded only once it is complete"),
    Mutant("cancel-leaves-queued-chunks", "worker/jobs.py",
           "    if status in (JobStatus.canceled, JobStatus.failed):\n        _end_chunk(q, job_id, first)",
           "    if False:\n        _end_chunk(q, job_id, first)",
           ("tests/test_service.py::test_cancel_a_running_job_keeps_what_is_done",),
           "cancel is ignored: a chunk neither skips a canceled job nor stops between batches nor kills its "
           "POV-Rays, its frames are still recorded and the next chunks still fed (each guard alone is "
           "enough, so all five go)",
           also=(("shadowgt/queue.py", "if redis.call('HGET', KEYS[1], 'status') == 'canceled' then return -1 end\n", ""),
                 ("worker/jobs.py", "        if st is None or st in (JobStatus.canceled, JobStatus.failed):\n            return True",
                  "        if st is None:\n            return True"),
                 ("worker/jobs.py", "            with watch:", "            if True:"),
                 ("shadowgt/queue.py", "if nxt is None or status is None or JobStatus(status.decode()) in TERMINAL:",
                  "if nxt is None or status is None or JobStatus(status.decode()) in (TERMINAL - {JobStatus.canceled}):"))),
    Mutant("rq-default-heartbeat-slack", "worker/worker.py",
           "return self.job_monitoring_interval + HEARTBEAT_SLACK_S", "return self.job_monitoring_interval + 60",
           ("tests/test_faults.py::test_worker_killed_mid_chunk_the_job_still_finishes",),
           "RQ's 60 s heartbeat slack: a dead worker's chunk waits past the bound"),
    Mutant("test-kills-the-worker-group-only", "tests/test_faults.py",
           "    killed = kill_worker_tree(victim)\n",
           "    os.killpg(victim.pid, 9); victim.wait(); killed = [(victim.pid, 'python3'), (0, 'python3 (spared)')]\n",
           ("tests/test_faults.py::test_worker_killed_mid_chunk_the_job_still_finishes",),
           "the old SIGKILL test (issue 16): the work horse survives; the test must notice"),
    Mutant("nearest-occluder-reversed", "shadowgt/instances.py",
           "        far = b if which == 0 else a", "        far = a if which == 0 else b",
           ("tests/test_instances.py::test_shadow_ids_are_the_nearest_occluder",
            "tests/test_instances.py::test_shadow_ids_need_the_order_where_shadows_overlap"),
           "where two objects block the sun, the one further from the receiver gets the pixel"),
    Mutant("solar-disc-too-wide", "shadowgt/truth/penumbra.py",
           "            radius[first:] = solar_disc_radius_deg(base.times_utc)",
           "            radius[first:] = 1.15 * solar_disc_radius_deg(base.times_utc)",
           ("tests/test_penumbra.py::test_the_renderer_samples_the_almanac_s_disc",),
           "the penumbra samples a disc 15 % wider than the Earth-Sun distance gives"),
    Mutant("penumbra-ignores-the-rim", "shadowgt/truth/penumbra.py",
           "                counts[i][1][hit] += 1", "                counts[i][1][hit] += int(weights[k] > 0)",
           ("tests/test_penumbra.py::test_penumbra_matches_the_disc_integrated_reference",),
           "the rim samples no longer bound the umbra and the lit set"),
    Mutant("clear-sky-ignores-the-sky", "shadowgt/passes.py",
           "                self._lighting = (k * dni, k * dhi)",
           "                self._lighting = (k * dni, np.full(n, cfg.SKY_AMBIENT))",
           ("tests/test_daylight.py::test_the_images_lit_shadowed_ratio_follows_dni_and_dhi",),
           "clear-sky images keep the default sky instead of DHI"),
    Mutant("ignore-penumbra-ignored", "shadowgt/evaluation.py",
           "    keep = np.ones(t.shape, bool) if ignore is None else ~np.asarray(ignore, bool)",
           "    keep = np.ones(t.shape, bool)",
           ("tests/test_penumbra.py::test_ignore_penumbra_counts_on_a_hand_made_4x4",),
           "evaluate(ignore_penumbra=True) still counts the half-lit pixels"),
    # Textures (issue 13.4)
    Mutant("texture-read-as-linear", "povtemplates/texture.pov", "gamma srgb", "gamma 1.0",
           ("tests/test_textures.py::test_a_uniform_texture_gives_the_images_and_masks_of_its_colour",
            "tests/test_textures.py::test_checkerboard_ground_in_plan_view"),
           "texels taken as linear albedo instead of sRGB-encoded"),
    Mutant("texture-ground-upside-down", "povtemplates/plan_paint.pov", "rotate <90, 0, 0>", "rotate <-90, 0, 0>",
           ("tests/test_textures.py::test_checkerboard_ground_in_plan_view",),
           "the plan view's image bottom-up runs south, not north"),
    Mutant("texture-box-v-from-centre", "shadowgt/scene.py", "yb=-half[2] * tf.scale,", "yb=0.0,",
           ("tests/test_textures.py::test_checkerboard_on_box_faces",),
           "box walls' tiles start at the box's mid-height, not its base"),
    Mutant("texture-box-east-wall-mirrored", "povtemplates/box_paint.pov",
           "rotate <0, -90, 0> translate <0, ${yb}, -${hz}>", "rotate <0, 90, 0> translate <0, ${yb}, -${hz}>",
           ("tests/test_textures.py::test_checkerboard_on_box_faces",),
           "the east wall's u runs south, mirrored seen from outside"),
    Mutant("texture-box-ignores-yaw", "povtemplates/box_paint.pov",
           "  rotate <0, ${rot_y}, 0> translate <${tx}, ${ty}, ${tz}>", "  translate <${tx}, ${ty}, ${tz}>",
           ("tests/test_textures.py::test_checkerboard_on_box_faces",),
           "a turned box's texture stays in the world's axes"),
    Mutant("texture-prism-wall-mirrored", "shadowgt/scene.py",
           "        right = np.array([-n[1], n[0]])", "        right = np.array([n[1], -n[0]])",
           ("tests/test_textures.py::test_checkerboard_on_prism_walls",),
           "prism walls' u runs right to left seen from outside"),
    Mutant("texture-prism-walls-one-projection", "shadowgt/scene.py",
           "        threshold = 1.0 - ((half_width + gap) / 2.0) / math.pi", "        threshold = 1.0",
           ("tests/test_textures.py::test_checkerboard_on_prism_walls",),
           "no wall picks its own direction: all share the first wall's projection"),
    Mutant("texture-in-the-mask-pass", "povtemplates/batch.pov",
           "  #macro Surface(Paint)\n    pigment { rgb 1 }\n    finish { ambient rgb <0, 0, 1>",
           "  #macro Surface(Paint)\n    pigment { Paint }\n    finish { ambient rgb <0, 0, 1>",
           ("tests/test_textures.py::test_masks_are_unchanged_byte_for_byte[exact]",),
           "the exact-mask pass paints with the texture instead of flat white"),
    Mutant("texture-not-in-the-albedo-buffer", "povtemplates/texture.pov",
           "#if (Pass = 1 | Pass = 2 | Pass = 5)", "#if (Pass = 1 | Pass = 2)",
           ("tests/test_textures.py::test_deferred_images_with_textures_equal_direct_ones",),
           "deferred shading's albedo pass sees white where the images see the texture"),
    Mutant("texture-threshold-ignores-texels", "shadowgt/truth/cast.py",
           "            values.append(load_texture(obj.texture.asset).darkest_albedo)",
           "            values.append(max(obj.color))",
           ("tests/test_textures.py::test_masks_are_unchanged_byte_for_byte[difference]",),
           "the difference threshold takes a textured surface's unused default colour",
           also=(("shadowgt/truth/cast.py",
                  "    values = [max(ground.color) if ground.texture is None else load_texture(ground.texture.asset).darkest_albedo]",
                  "    values = [max(ground.color)]"),)),
    Mutant("texture-and-color-both", "shadowgt/models.py",
           '    def _color_or_texture(self) -> "Ground":\n        if self.texture is not None and "color" in self.model_fields_set:',
           '    def _color_or_texture(self) -> "Ground":\n        if False:',
           ("tests/test_textures.py::test_color_and_texture_together_are_refused",),
           "a ground with both color and texture is taken"),
    Mutant("texture-any-asset-kind", "shadowgt/models.py",
           '        if info.kind != "image":', "        if False:",
           ("tests/test_textures.py::test_api_checks_texture_assets_for_the_caller",),
           "a mesh asset is taken as a texture"),
    Mutant("texture-any-owner", "shadowgt/models.py",
           "            info = store.get(texture.asset, owner)", "            info = store.get(texture.asset, None)",
           ("tests/test_textures.py::test_api_checks_texture_assets_for_the_caller",),
           "another key's image is taken as a texture"),
    Mutant("texture-filter-takes-any-file-literal", "povtemplates/__init__.py",
           'lambda m: " png " if m.group(1) in allowed_files else m.group(0)', 'lambda m: " png "',
           ("tests/test_textures.py::test_the_filter_accepts_only_the_generated_file_names",),
           'the scene filter accepts any png "NAME" literal'),
    Mutant("texture-runner-takes-any-file-name", "shadowgt/povray.py",
           "                if not TEXTURE_FILE_NAME.fullmatch(name):\n", "                if False:\n",
           ("tests/test_textures.py::test_the_filter_accepts_only_the_generated_file_names",),
           "extra files under any name, ../ included, are written and named in the scene"),
    Mutant("texture-color-written-out", "shadowgt/models.py", '        data.pop("color", None)', "        pass",
           ("tests/test_textures.py::test_a_textured_request_survives_its_own_round_trip",),
           "the stored request holds the default colour beside the texture: the worker refuses it"),
    Mutant("texture-alpha-kept", "shadowgt/texture.py",
           '    Image.fromarray(np.ascontiguousarray(rgb), "RGB").save(buf, "PNG", compress_level=1)',
           '    (Image.open(io.BytesIO(data)) if data[:4] == b"\\x89PNG" else Image.fromarray(rgb)).save(buf, "PNG")',
           ("tests/test_textures.py::test_alpha_palette_and_jpeg_textures_are_opaque_rgb",),
           "a PNG is handed to POV-Ray as uploaded: alpha (transparency), palette and colour chunks kept"),
    Mutant("http-evaluate-drops-ignore-penumbra", "service/routes/evaluate.py",
           '"ignore_penumbra": ignore_penumbra}', '"ignore_penumbra": False}',
           ("tests/test_evaluate.py::test_api_ignore_penumbra_gives_the_python_api_s_counts",),
           "POST evaluate takes ignore_penumbra but the worker never gets it"),
    Mutant("building-features-share-one-hull", "shadowgt/instances.py",
           "        out.append((inst, _footprint_points(obj, polys), bounds))",
           "        out.append((inst, hull_points(obj), bounds))",
           ("tests/test_instances.py::test_each_building_feature_is_its_own_instance",),
           "the nearest occluder orders a building feature by the whole buildings object's hull"),
    Mutant("building-feature-traced-in-the-block-s-region", "shadowgt/instances.py",
           "                  for _, shell, _, height in polys]\n",
           "                  for _, shell, _, height in obj.footprints()]\n",
           ("tests/test_instances.py::test_a_city_block_traces_each_feature_only_in_its_own_shadow_region",),
           "each feature's one-caster pass traced over the whole block's shadow region (40 features: 40 times)"),
    # The traced region, tighter (issue 15)
    Mutant("region-convex-drops-receivers", "shadowgt/region.py", "        meets[k] = False", "        meets[:] = False",
           ("tests/test_region.py::test_convex_region_masks_equal_whole_frame_traces",),
           "a convex caster's shadow on another object is left out of the region (only its ground shadow kept)"),
    Mutant("region-tree-taken-for-convex", "shadowgt/scene.py",
           "            out.append(isinstance(obj, (Box, Cylinder, Sphere, Cone)))",
           "            out.append(isinstance(obj, (Box, Cylinder, Sphere, Cone, Tree)))",
           ("tests/test_region.py::test_convex_flags_name_the_solids_that_cannot_shadow_themselves",
            "tests/test_region.py::test_region_keeps_the_shadows_a_tree_or_a_concave_prism_casts_on_itself"),
           "a tree's crown shadowing its trunk falls outside the traced region"),
    Mutant("region-a-window-left-out", "shadowgt/passes.py",
           "                for fut in [pool.submit(one, win) for win in windows]:",
           "                for fut in [pool.submit(one, win) for win in windows[:-1]]:",
           ("tests/test_region.py::test_several_windows_trace_the_same_masks_as_one",),
           "one of a batch's windows is never traced"),
    # Kinds of truth through one registry (issue 20)
    Mutant("reused-frame-copies-the-mask-only", "shadowgt/pipeline.py",
           "            for kind in self._write_order:\n                kind.reuse(source, target)",
           "            for kind in self._write_order:\n                if kind.marks_done:\n                    kind.reuse(source, target)",
           ("tests/test_truth_registry.py::test_a_kind_named_in_the_registry_is_made_for_every_frame_and_served",),
           "a reused frame copies the mask alone: the other kinds' files are missing for it"),
    Mutant("night-frame-writes-the-mask-only", "shadowgt/pipeline.py",
           "        self._write(index, {kind: kind.night(index) for kind in self.kinds})",
           "        self._write(index, {kind: kind.night(index) if kind.marks_done else [] for kind in self.kinds})",
           ("tests/test_truth_registry.py::test_a_kind_named_in_the_registry_is_made_for_every_frame_and_served",),
           "a night frame gets its empty mask alone: the other kinds write nothing for it"),
    Mutant("skip-night-band-too-narrow", "shadowgt/timeline.py",
           "BAND_LOW_DEG, BAND_HIGH_DEG = -1.25, 0.4", "BAND_LOW_DEG, BAND_HIGH_DEG = -0.6, 0.4",
           ("tests/test_plan.py::test_skip_night_instants_are_the_frames_the_full_plan_keeps[place1-2012-12-01]",),
           "frames under SPA's refraction cut-off are sorted by the interpolated sun alone"),
    Mutant("packed-suns-weighed-in-reverse", "povtemplates/batch.pov",
           "#declare PackWeight = pow(2, J) / PackMax;", "#declare PackWeight = pow(2, PackCounts[K] - 1 - J) / PackMax;",
           ("tests/test_packed_masks.py::test_packed_passes_equal_a_frame_a_sun_on_the_urban_block",
            "tests/test_packed_masks.py::test_packed_caster_passes_equal_a_frame_a_sun"),
           "a packed frame's bit j is read as sun j although the lights weigh the suns the other way round"),
    Mutant("packed-green-light-casts-shadows", "povtemplates/batch.pov",
           "color rgb <0, PackWeight, 0> parallel point_at <0, 0, 0> shadowless }",
           "color rgb <0, PackWeight, 0> parallel point_at <0, 0, 0> }",
           ("tests/test_packed_masks.py::test_packed_passes_equal_a_frame_a_sun_on_the_urban_block",
            "tests/test_packed_masks.py::test_a_job_stores_the_same_files_packed_or_a_frame_a_sun"),
           "the packed pass's facing light is blocked like the sun: no cast shadow is ever seen"),
    Mutant("packed-sky-read-as-surface", "shadowgt/mask.py",
           "    out[..., 2] = packed[None, ..., 2] > 0\n", "    out[..., 2] = 1\n",
           ("tests/test_packed_masks.py::test_packed_passes_equal_a_frame_a_sun_on_the_urban_block",
            "tests/test_packed_masks.py::test_a_job_stores_the_same_files_packed_or_a_frame_a_sun"),
           "unpacking marks the sky as a surface: the sky turns up in the attached-shadow masks"),
    Mutant("packed-overflow-unchecked", "shadowgt/mask.py",
           "    if count < bits and ((red | green) >> count).any():", "    if False:",
           ("tests/test_packed_masks.py::test_unpacking_refuses_what_no_packed_render_gives[4-4-2-above]",
            "tests/test_packed_masks.py::test_a_packed_frame_out_of_bounds_fails_the_frame_not_the_worker"),
           "a packed render holding more suns than asked for is read without a word"),
    Mutant("repeated-query-parameter-accepted", "service/app.py",
           "        dependencies=[Depends(single_query_values)],\n", "",
           ("tests/test_hostile_inputs.py::test_a_query_parameter_given_twice_is_422_naming_it[/v1/jobs-limit=1&limit=2-limit]",),
           "?limit=1&limit=2 answers 200 with the last value, dropping the first without a word"),
    Mutant("lab-late-401-wipes-typed-key", "service/static/app.js",
           "  if (f.hidden) $(\"#api-key\").value = apiKey();\n", "  $(\"#api-key\").value = apiKey();\n",
           ("tests/test_lab_browser.py::test_with_api_keys_the_page_asks_for_one_and_previews_are_per_key",),
           "a 401 that lands after the user typed a key empties the field, and the page submits no key"),
]


def scratch_copy() -> Path:
    """The tracked files of the worktree (as they are now) in a fresh folder under /tmp."""
    dest = Path(tempfile.mkdtemp(prefix="shadowgt-mutants-"))
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    for rel in files.decode().split("\0"):
        if rel and (ROOT / rel).is_file():
            (dest / rel).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / rel, dest / rel)
    return dest


def run_tests(copy: Path, tests: tuple[str, ...], timeout_s: float) -> tuple[dict[str, str], float, str]:
    """{test id: passed | failed | error | skipped | missing}, seconds, output tail."""
    report = copy / ".mutant-junit.xml"
    report.unlink(missing_ok=True)
    env = dict(os.environ, PYTHONPATH=str(copy), PYTHONDONTWRITEBYTECODE="1")
    t0 = time.monotonic()
    try:
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--junitxml", str(report),
                               *tests], cwd=copy, env=env, capture_output=True, text=True, timeout=timeout_s)
        tail = (proc.stdout + proc.stderr)[-1500:]
    except subprocess.TimeoutExpired as e:
        tail = f"timed out after {timeout_s} s: {e}"
    elapsed = time.monotonic() - t0
    outcome = {t: "missing" for t in tests}
    if report.is_file():
        for case in ET.parse(report).getroot().iter("testcase"):
            file = case.get("classname", "").replace(".", "/") + ".py"
            node = f"{file}::{case.get('name')}"
            kids = {child.tag for child in case}
            outcome[node] = ("failed" if "failure" in kids else "error" if "error" in kids
                             else "skipped" if "skipped" in kids else "passed")
    def of(test: str) -> str:
        if test in outcome and outcome[test] != "missing":
            return outcome[test]
        # A parametrized test named without its parameters: all of its cases.
        cases = {o for node, o in outcome.items() if node.startswith(test + "[")}
        return cases.pop() if len(cases) == 1 else ("partly failed" if "failed" in cases else "missing")

    return {t: of(t) for t in tests}, elapsed, tail


def apply(copy: Path, m: Mutant) -> dict[str, str]:
    """Patch the copy; the original text of each file touched."""
    originals: dict[str, str] = {}
    for rel, old, new in m.patches():
        path = copy / rel
        text = path.read_text(encoding="utf-8")
        originals.setdefault(rel, text)
        count = text.count(old)
        if count != 1:
            raise SystemExit(f"mutant {m.name}: the snippet occurs {count} times in {rel}, not once")
        path.write_text(text.replace(old, new), encoding="utf-8")
    return originals


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("-k", action="append", default=[], help="only mutants whose name contains this (repeatable)")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--json", help="write the table here as JSON too")
    ap.add_argument("--timeout-s", type=float, default=600, help="per pytest run")
    ap.add_argument("--no-baseline", action="store_true", help="skip the unmutated run")
    a = ap.parse_args()
    chosen = [m for m in MUTANTS if not a.k or any(k in m.name for k in a.k)]
    if a.list:
        for m in chosen:
            print(f"{m.name:40s} {', '.join(dict.fromkeys(p for p, _, _ in m.patches())):34s} {m.why}")
        return 0
    copy = scratch_copy()
    rows, ok = [], True
    try:
        if not a.no_baseline:
            tests = tuple(dict.fromkeys(t for m in chosen for t in m.tests))
            outcome, secs, tail = run_tests(copy, tests, a.timeout_s * 2)
            bad = {t: o for t, o in outcome.items() if o != "passed"}
            print(f"baseline: {len(tests) - len(bad)} of {len(tests)} tests pass unmutated ({secs:.0f} s)")
            if bad:
                print(json.dumps(bad, indent=2), tail, sep="\n")
                return 1
        print(f"{'mutant':40s} {'result':8s} {'time':>6s}  tests")
        for m in chosen:
            originals = apply(copy, m)
            try:
                outcome, secs, tail = run_tests(copy, m.tests, a.timeout_s)
            finally:
                for rel, text in originals.items():
                    (copy / rel).write_text(text, encoding="utf-8")
            caught = all(o == "failed" for o in outcome.values())
            ok &= caught
            rows.append({"mutant": m.name, "files": sorted({p for p, _, _ in m.patches()}), "why": m.why, "caught": caught,
                         "seconds": round(secs, 1), "tests": outcome})
            print(f"{m.name:40s} {'caught' if caught else 'MISSED':8s} {secs:5.0f}s  "
                  + ", ".join(f"{t.split('::')[-1]}={o}" for t, o in outcome.items()), flush=True)
            if not caught:
                print(tail)
    finally:
        shutil.rmtree(copy, ignore_errors=True)
    print(f"{sum(r['caught'] for r in rows)} of {len(rows)} mutants caught")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(rows, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
