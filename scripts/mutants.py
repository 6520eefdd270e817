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
    Mutant("solar-disc-too-wide", "shadowgt/pipeline.py",
           "            radius[first:] = solar_disc_radius_deg(base.times_utc)",
           "            radius[first:] = 1.15 * solar_disc_radius_deg(base.times_utc)",
           ("tests/test_penumbra.py::test_the_renderer_samples_the_almanac_s_disc",),
           "the penumbra samples a disc 15 % wider than the Earth-Sun distance gives"),
    Mutant("penumbra-ignores-the-rim", "shadowgt/pipeline.py",
           "            counts[i][1][hit] += 1", "            counts[i][1][hit] += int(weights[k] > 0)",
           ("tests/test_penumbra.py::test_penumbra_matches_the_disc_integrated_reference",),
           "the rim samples no longer bound the umbra and the lit set"),
    Mutant("clear-sky-ignores-the-sky", "shadowgt/pipeline.py",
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
    Mutant("texture-threshold-ignores-texels", "shadowgt/pipeline.py",
           "            values.append(load_texture(obj.texture.asset).darkest_albedo)",
           "            values.append(max(obj.color))",
           ("tests/test_textures.py::test_masks_are_unchanged_byte_for_byte[difference]",),
           "the difference threshold takes a textured surface's unused default colour",
           also=(("shadowgt/pipeline.py",
                  "    values = [max(ground.color) if ground.texture is None else load_texture(ground.texture.asset).darkest_albedo]",
                  "    values = [max(ground.color)]"),)),
    Mutant("texture-and-color-both", "shadowgt/request/ground.py",
           '    def _color_or_texture(self) -> "Ground":\n        if self.texture is not None and "color" in self.model_fields_set:',
           '    def _color_or_texture(self) -> "Ground":\n        if False:',
           ("tests/test_textures.py::test_color_and_texture_together_are_refused",),
           "a ground with both color and texture is taken"),
    Mutant("texture-any-asset-kind", "shadowgt/request/assets.py",
           '        if info.kind != "image":', "        if False:",
           ("tests/test_textures.py::test_api_checks_texture_assets_for_the_caller",),
           "a mesh asset is taken as a texture"),
    Mutant("texture-any-owner", "shadowgt/request/assets.py",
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
    Mutant("texture-color-written-out", "shadowgt/request/surface.py", '        data.pop("color", None)', "        pass",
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
    Mutant("region-a-window-left-out", "shadowgt/pipeline.py",
           "                        for fut in [pool.submit(one, win) for win in windows]:",
           "                        for fut in [pool.submit(one, win) for win in windows[:-1]]:",
           ("tests/test_region.py::test_several_windows_trace_the_same_masks_as_one",),
           "one of a batch's windows is never traced"),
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
           "dependencies=[Depends(single_query_values),\n", "dependencies=[\n",
           ("tests/test_hostile_inputs.py::test_a_query_parameter_given_twice_is_422_naming_it[/v1/jobs-limit=1&limit=2-limit]",),
           "?limit=1&limit=2 answers 200 with the last value, dropping the first without a word"),
    Mutant("lab-late-401-wipes-typed-key", "service/static/js/api.js",
           "  if (f.hidden) $(\"#api-key\").value = apiKey();\n", "  $(\"#api-key\").value = apiKey();\n",
           ("tests/test_lab_browser.py::test_with_api_keys_the_page_asks_for_one_and_previews_are_per_key",),
           "a 401 that lands after the user typed a key empties the field, and the page submits no key"),
    Mutant("lab-guide-link-wrong-anchor", "service/static/index.html",
           'href="/guide/lab/#pose-points"', 'href="/guide/lab/#pose"',
           ("tests/test_lab_browser.py::test_the_modules_load_cleanly_and_each_section_links_its_guide",),
           "a section's guide link points at an anchor docs/lab.md does not have"),
    Mutant("lab-fill-skips-objects-check", "service/static/js/errors.js",
           "  if (prefixes === null) for (const recheck of ownChecks.values()) recheck();\n", "",
           ("tests/test_scenes_lab.py::test_campus_preset_upload_mesh_and_render",),
           "filling the form (a preset) leaves the objects editor's check as it was: a mesh named by its file is not flagged"),
    Mutant("guide-serves-outside-its-folder", "service/routes/guide.py",
           "    return await _files(site).get_response(relative, request.scope)\n",
           "    from fastapi.responses import FileResponse\n"
           "    target = site / path\n"
           "    return FileResponse(target / \"index.html\" if target.is_dir() else target)\n",
           ("tests/test_docs_site.py::test_the_guide_serves_nothing_outside_its_folder",),
           "/guide/ joins the URL's path to the site folder itself: %2e%2e walks out of it"),
    # Claims the docs make that no test proved (issue 24, items 4-9)
    Mutant("request-schema-takes-whole-docstring", "shadowgt/request/base.py",
           "    return _NUMPYDOC_SECTION.split(inspect.cleandoc(model.__doc__), maxsplit=1)[0] or None",
           "    return inspect.cleandoc(model.__doc__)",
           ("tests/test_request_docs.py::test_the_schema_keeps_the_docstrings_opening_only",),
           "the JSON schema (OpenAPI, the lab form's hints) carries each model's whole numpydoc reference"),
    Mutant('footage-times-without-speedup', 'shadowgt/footage/probe.py',
           'ns = t0 + np.rint(ticks * (num * 1e9 / den) * speedup).astype(np.int64)',
           'ns = t0 + np.rint(ticks * (num * 1e9 / den)).astype(np.int64)',
           ('tests/test_footage_probe.py::test_speedup_and_start_override', 'tests/test_footage_probe.py::test_footage_times_is_public',),
           "a time-lapse video's frames are timed as if played in real time"),
    Mutant('footage-times-from-pts-zero', 'shadowgt/footage/probe.py',
           '    ticks = index.pts - index.pts[0]\n',
           '    ticks = index.pts\n',
           ('tests/test_footage_probe.py::test_out_of_order_pts_are_sorted_with_a_warning',),
           "frame times count from pts 0, not from the first frame's pts"),
    Mutant('footage-pts-unsorted', 'shadowgt/footage/probe.py',
           '    order = np.argsort(pts, kind="stable")\n',
           '    order = np.arange(len(pts))\n',
           ('tests/test_footage_probe.py::test_out_of_order_pts_are_sorted_with_a_warning', 'tests/test_footage_decode.py::test_out_of_order_pts_decode_by_presentation_order',),
           'frames are numbered in decode order, not presentation order'),
    Mutant('footage-intra-codec-reorder-window', 'shadowgt/footage/probe.py',
           'window = 0 if codec.intra_only or not codec.reorder else cfg.FOOTAGE_REORDER_WINDOW',
           'window = cfg.FOOTAGE_REORDER_WINDOW',
           ('tests/test_footage_probe.py::test_out_of_order_pts_are_sorted_with_a_warning',),
           "an intra-only codec's shuffled pts pass as B-frame reordering: no warning, seeking on"),
    Mutant('footage-creation-time-ignored', 'shadowgt/footage/probe.py',
           't = container_instant(created, zone) if created else None',
           't = None',
           ('tests/test_footage_probe.py::test_mp4_times_are_creation_time_plus_pts',),
           "a video's creation_time is not read: every video needs start"),
    Mutant('footage-container-list-open', 'shadowgt/footage/probe.py',
           '    if container.format.name not in VIDEO_FORMATS:\n',
           '    if False:\n',
           ('tests/test_footage_probe.py::test_unknown_and_corrupt_files_are_refused',),
           'any format FFmpeg opens (text as a tty video, GIF) is taken as footage'),
    Mutant('footage-truncation-unchecked', 'shadowgt/footage/probe.py',
           '    if stream.frames and packets < stream.frames:\n',
           '    if False:\n',
           ('tests/test_footage_probe.py::test_truncated_videos_are_refused[cut.mp4-kw0]', 'tests/test_footage_probe.py::test_truncated_videos_are_refused[cut.avi-kw2]',),
           'a video holding fewer frames than its header lists passes (a truncated MP4 or AVI)'),
    Mutant('footage-mkv-truncation-unchecked', 'shadowgt/footage/probe.py',
           '    if declared_s - shown_s > max(2 * step, 0.05):\n',
           '    if False:\n',
           ('tests/test_footage_probe.py::test_truncated_videos_are_refused[cut.mkv-kw1]',),
           'a Matroska file ending before its declared duration passes'),
    Mutant('footage-packets-unbounded', 'shadowgt/footage/probe.py',
           '        if len(pts) + discarded >= cfg.FOOTAGE_MAX_VIDEO_FRAMES:\n',
           '        if False:\n',
           ('tests/test_footage_probe.py::test_the_packets_read_are_bounded',),
           'the probe reads any number of packets'),
    Mutant('footage-mirror-accepted', 'shadowgt/footage/probe.py',
           '    if a * d - b * c < 0:\n',
           '    if False:\n',
           ('tests/test_footage_probe.py::test_other_display_matrices_are_refused',),
           'a mirrored display matrix is taken as a rotation'),
    Mutant('footage-rotated-size-not-turned', 'shadowgt/footage/probe.py',
           '    if index.rotation_deg in (90, 270):\n        width, height = height, width\n',
           '',
           ('tests/test_footage_probe.py::test_a_quarter_turn_display_matrix_is_applied[90-90]',),
           'a video turned a quarter reports its coded size, not the size it is shown (and decoded) at'),
    Mutant('footage-rotation-not-applied', 'shadowgt/footage/decode.py',
           '        quarter = self.index.rotation_deg // 90\n',
           '        quarter = 0\n',
           ('tests/test_footage_decode.py::test_the_display_rotation_is_applied',),
           'decoded frames of a rotated video come sideways'),
    Mutant('footage-rotation-clockwise', 'shadowgt/footage/decode.py',
           'np.rot90(rgb, k=quarter)',
           'np.rot90(rgb, k=-quarter)',
           ('tests/test_footage_decode.py::test_the_display_rotation_is_applied',),
           'the display rotation is applied the wrong way round'),
    Mutant('footage-seek-always-from-start', 'shadowgt/footage/decode.py',
           'self._seek(self.keyframes[k] if attempt <= cfg.FOOTAGE_MAX_SEEK_RETRIES else 0)',
           'self._seek(0)',
           ('tests/test_footage_decode.py::test_seeking_skips_the_frames_between_samples',),
           'every sample decodes the video from its start'),
    Mutant('footage-never-seek-forward', 'shadowgt/footage/decode.py',
           '        seek = self._packets is None or self.last >= w or self.index.decode_pos[self.keyframes[k]] > self.packet_pos\n',
           '        seek = self._packets is None or self.last >= w\n',
           ('tests/test_footage_decode.py::test_seeking_skips_the_frames_between_samples',),
           'the decoder plods through every frame between samples'),
    Mutant('footage-overshoot-same-keyframe', 'shadowgt/footage/decode.py',
           '            seek, k = True, max(k - 1, 0)',
           '            seek, k = True, k',
           ('tests/test_footage_decode.py::test_a_seek_that_lands_past_the_frame_steps_back',),
           'a seek that lands past the frame is retried at the same keyframe, then the start'),
    Mutant('footage-pictures-of-a-packet-lost', 'shadowgt/footage/decode.py',
           'self._pending.extend(self.stream.decode(packet))',
           'self._pending.extend(self.stream.decode(packet)[:1])',
           ('tests/test_footage_decode.py::test_frames_decode_by_number_in_every_container[mp4-libx264-yuv420p-opts0]',),
           'a packet that flushes several pictures (the last of a B-frame video) hands out only the first'),
    Mutant('footage-shared-pts-misnumbered', 'shadowgt/footage/decode.py',
           '            n = self.last + 1  # a pts shared with the frame before\n',
           '            pass\n',
           ('tests/test_footage_decode.py::test_frames_sharing_a_pts_decode_in_order',),
           'two frames sharing a pts are both taken for the first: the second frame is never found'),
    Mutant('footage-subsec-ignored', 'shadowgt/footage/times.py',
           'frac_ns = int(digits.group(1).ljust(9, "0")) if digits else 0',
           'frac_ns = 0',
           ('tests/test_footage_stills.py::test_exif_times_with_subseconds_and_offsets_to_the_microsecond',),
           'SubSecTimeOriginal is ignored'),
    Mutant('footage-subsec-as-nanoseconds', 'shadowgt/footage/times.py',
           'digits.group(1).ljust(9, "0")',
           'digits.group(1).rjust(9, "0")',
           ('tests/test_footage_stills.py::test_exif_times_with_subseconds_and_offsets_to_the_microsecond',),
           'SubSecTimeOriginal "25" read as 25 ns, not 0.25 s'),
    Mutant('footage-exif-offset-sign', 'shadowgt/footage/times.py',
           '* (-1 if sign == "-" else 1)',
           '* (1 if sign == "-" else -1)',
           ('tests/test_footage_stills.py::test_exif_times_with_subseconds_and_offsets_to_the_microsecond',),
           'OffsetTimeOriginal applied the wrong way'),
    Mutant('footage-dst-guessed', 'shadowgt/footage/times.py',
           '    if early.utcoffset() == late.utcoffset():\n        return early\n',
           '    return early\n',
           ('tests/test_footage_stills.py::test_an_ambiguous_autumn_time_is_refused_by_name_unless_it_has_an_offset', 'tests/test_footage_stills.py::test_stills_across_a_spring_dst_change',),
           'a local time the clocks repeat or skip is guessed (the first offset) instead of refused'),
    Mutant('footage-stills-by-name', 'shadowgt/footage/stills.py',
           '    order = sorted(range(len(timed)), key=lambda i: (timed[i][1][0], natural_key(timed[i][0].name)))\n',
           '    order = list(range(len(timed)))\n',
           ('tests/test_footage_stills.py::test_exif_times_with_subseconds_and_offsets_to_the_microsecond', 'tests/test_footage_decode.py::test_stills_decode_in_time_order_with_their_orientation',),
           'stills are ordered by name, not by their EXIF time'),
    Mutant('footage-names-sorted-lexically', 'shadowgt/footage/stills.py',
           'sorted(src.names, key=natural_key)',
           'sorted(src.names)',
           ('tests/test_footage_stills.py::test_stills_without_exif_are_timed_by_interval_in_name_order',),
           'frame_10 sorts before frame_2'),
    Mutant('footage-mixed-sizes', 'shadowgt/footage/stills.py',
           '        if (s.width_px, s.height_px) != (first.width_px, first.height_px):\n',
           '        if False:\n',
           ('tests/test_footage_stills.py::test_mixed_still_sizes_name_the_file',),
           'stills of different sizes pass'),
    Mutant('footage-exif-timezone-silent', 'shadowgt/footage/stills.py',
           '        if zoned:\n',
           '        if False:\n',
           ('tests/test_footage_stills.py::test_local_exif_times_use_the_timezone_and_warn',),
           'local EXIF times read in timezone without a warning'),
    Mutant('footage-jpeg-end-unchecked', 'shadowgt/footage/stills.py',
           '        return not data.rstrip(b"\\0").endswith(b"\\xff\\xd9")\n',
           '        return False\n',
           ('tests/test_footage_stills.py::test_truncated_zips_and_stills_are_refused',),
           'a JPEG without its end-of-image marker passes'),
    Mutant('footage-zip-ratio-unchecked', 'shadowgt/footage/archive.py',
           '        if info.file_size > max_ratio * max(info.compress_size, 1):\n',
           '        if False:\n',
           ('tests/test_footage_stills.py::test_zip_bombs_and_oversized_zips_are_refused',),
           "a zip bomb's members are inflated"),
    Mutant('footage-camera-limit-unchecked', 'shadowgt/footage/info.py',
           '    if max(width_px, height_px) > cfg.MAX_IMAGE_SIDE_PX or width_px * height_px > cfg.MAX_IMAGE_PIXELS:\n',
           '    if False:\n',
           ('tests/test_footage_probe.py::test_resolution_over_the_camera_limit_is_refused',),
           'footage larger than any camera passes'),
    Mutant('footage-error-unpicklable', 'shadowgt/errors.py',
           '        return (type(self), (self.field, self.msg))\n',
           '        return super().__reduce__()\n',
           ('tests/test_footage_probe.py::test_the_answer_and_errors_survive_pickling',),
           "a FootageError raised in the probe's subprocess cannot be unpickled in the API"),
    Mutant('mp4-odd-sides-cropped', 'shadowgt/footage/video.py',
           '        a = np.pad(a, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")\n',
           '        a = a[: h - h % 2, : w - w % 2]\n',
           ('tests/test_footage_decode.py::test_write_mp4_plays_back_every_frame_with_odd_sides_padded',),
           'an odd side is cropped (the picture loses a column) instead of padded',
           also=(('shadowgt/footage/video.py', 'stream.height, stream.width = size[0] + size[0] % 2, size[1] + size[1] % 2', 'stream.height, stream.width = size[0] - size[0] % 2, size[1] - size[1] % 2'),)),
    Mutant('footage-cli-option-names', 'shadowgt/footage/command.py',
           '{"interval_s": "--interval-s"}',
           '{}',
           ('tests/test_footage_cli.py::test_probe_errors_name_the_option',),
           'the CLI names --interval_s, an option it does not have'),
    Mutant("footage-quicktime-date-last", "shadowgt/footage/probe.py",
           '_CREATION_KEYS = ("com.apple.quicktime.creationdate", "creation_time")',
           '_CREATION_KEYS = ("creation_time", "com.apple.quicktime.creationdate")',
           ("tests/test_footage_probe.py::test_quicktime_creationdate_comes_first_and_keeps_its_offset",),
           "a phone's creation_time (the file's clock) wins over its creationdate (the recording's, with offset)"),
    Mutant("footage-loaded-by-import-shadowgt", "shadowgt/__init__.py",
           '__version__ = "0.2.0"\n', 'from shadowgt.footage.probe import footage_times  # noqa: E402\n__version__ = "0.2.0"\n',
           ("tests/test_footage_cli.py::test_the_command_line_does_not_load_the_footage_package",),
           "import shadowgt (every command line start) loads the footage package"),
    Mutant("lax-query-path-form-values", "service/app.py",
           "\n                      Depends(strict_parameters)],", "],",
           ("tests/test_strict_params.py::test_every_typed_path_and_query_parameter_takes_only_its_json_text",
            "tests/test_strict_params.py::test_every_typed_form_field_takes_only_its_json_text",
            "tests/test_strict_params.py::test_the_issues_examples"),
           "query, path and form values parsed laxly: ?latitude_deg=4_5 reads 45, /frames/1.0/ frame 1, purge=yes purges"),
    Mutant("pose-body-lax-integers", "service/schemas.py",
           "    width_px: Count = Field(ge=1, le=MAX_IMAGE_SIDE_PX)\n", "    width_px: int = Field(ge=1, le=MAX_IMAGE_SIDE_PX)\n",
           ("tests/test_strict_params.py::test_every_typed_field_of_every_json_body_takes_only_json_numbers_and_booleans",
            "tests/test_strict_params.py::test_the_issues_examples"),
           "POST /v1/camera-poses takes 640.0 and \"640\" for width_px"),
    Mutant("sun-time-union-internals-in-loc", "service/schemas.py",
           "        if isinstance(value, dict):\n            return _TIME_FORM.validate_python(value)\n        return _INSTANT.validate_python(value)\n",
           "        return handler(value)\n",
           ("tests/test_strict_params.py::test_every_typed_field_of_every_json_body_takes_only_json_numbers_and_booleans",),
           "POST /v1/sun's errors name pydantic's union members (time.TimeRange.step_s beside a datetime error)"),
    Mutant("lax-parameter-422-before-401", "service/params.py",
           "        caller(request)  # a caller without a key", "        pass  # a caller without a key",
           ("tests/test_strict_params.py::test_a_caller_without_a_key_gets_401_before_a_word_about_its_parameters",),
           "a caller without a key learns which parameters are malformed (422) before it is told to bring a key"),
    Mutant("openapi-without-common-answers", "service/app.py",
           "doc = document_common_answers(add_body_schemas(default_openapi(), BODY_MODELS), app.routes)",
           "doc = add_body_schemas(default_openapi(), BODY_MODELS)",
           ("tests/test_openapi_answers.py::test_without_a_key_every_v1_operation_answers_401_as_documented",
            "tests/test_openapi_answers.py::test_with_redis_down_every_answer_is_documented_and_no_5xx_but_503",
            "tests/test_openapi_answers.py::test_a_body_over_its_limit_is_413_as_documented"),
           "the document leaves out the 401, 413 and 503 that the key check, the body guard and Redis give"),
    Mutant("png-bomb-answers-422", "shadowgt/assets.py",
           'pixels ({e})"[:300], status=413)', 'pixels ({e})"[:300], status=422)',
           ("tests/test_openapi_answers.py::test_a_png_bomb_is_413_as_documented[50000]",),
           "a 50000×50000 PNG (over Pillow's own bound) answers 422 where the document says 413 for a size limit"),
    Mutant("sandbox-keeps-root-capabilities", "shadowgt/sandbox.py",
           '            "--unshare-user", "--uid", str(SANDBOX_UID), "--gid", str(SANDBOX_UID), "--disable-userns",\n'
           '            "--cap-drop", "ALL",\n', "",
           ("tests/test_sandbox.py::test_inside_the_sandbox_there_is_no_capability_mount_or_device",),
           "a root worker's POV-Ray keeps every capability (CapEff 000001fffeffffff): tmpfs mounts and mknod work"),
    Mutant("sandbox-without-seccomp", "shadowgt/sandbox.py",
           "    fd = filter_fd()\n", "    fd = None\n",
           ("tests/test_sandbox.py::test_the_seccomp_filter_refuses_what_an_unprivileged_process_may_do",),
           "bubblewrap loads no seccomp filter: keyctl, a nested user namespace and the like reach the kernel"),
    Mutant("sandbox-with-network", "shadowgt/sandbox.py",
           '"--unshare-pid", "--unshare-net", ', '"--unshare-pid", ',
           ("tests/test_sandbox.py::test_the_sandbox_has_no_network",),
           "POV-Ray shares the worker's network: it reaches a listener on the host's 127.0.0.1 (Redis)"),
    Mutant("sandbox-without-pid-namespace", "shadowgt/sandbox.py",
           '"--new-session", "--unshare-pid", ', '"--new-session", ',
           ("tests/test_sandbox.py::test_a_timeout_kills_the_whole_sandboxed_tree",),
           "no PID namespace: a timed-out POV-Ray's children outlive it and the wait hangs (pytest-timeout fails it)"),
    Mutant("another-keys-footage-overlay", "service/routes/footage.py",
           "    owned_job(queue, job_id, owner)\n    if index < 0:", "    if index < 0:",
           ("tests/test_key_isolation.py::test_another_key_gets_404_for_every_route_that_takes_an_id",),
           "a key reads another key's footage overlays (GET /v1/jobs/{id}/frames/{n}/footage-overlay.png)"),
    Mutant("evaluate-against-another-keys-job", "service/routes/evaluate.py",
           "state = await run_in_threadpool(owned_job, queue, job_id, owner)",
           "state = await run_in_threadpool(queue.get, job_id)",
           ("tests/test_key_isolation.py::test_another_key_gets_404_for_every_route_that_takes_an_id",),
           "a key evaluates predictions against another key's job (its masks leak through precision and recall)"),
    Mutant("another-keys-backdrop", "service/routes/previews.py",
           "        info = AssetStore.in_data_dir(data_root).get(asset_id, owner)",
           "        info = AssetStore.in_data_dir(data_root).get(asset_id, None)",
           ("tests/test_key_isolation.py::test_another_key_cannot_use_an_object_from_a_body",),
           "a preview takes another key's image as its backdrop"),
    Mutant("another-keys-mesh", "shadowgt/request/assets.py",
           "            info = store.get(obj.asset, owner)", "            info = store.get(obj.asset, None)",
           ("tests/test_key_isolation.py::test_another_key_cannot_use_an_object_from_a_body",),
           "a job or preview renders another key's mesh asset"),
    Mutant("openapi-without-links", "service/app.py",
           "            app.openapi_schema = add_links(doc)\n", "            app.openapi_schema = doc\n",
           ("tests/test_schemathesis.py::test_the_links_lead_from_each_new_object_to_where_it_is_used",),
           "the document has no links: the stateful fuzzer never goes from a new job to its footage, overlays and evaluations"),
    Mutant("heightfield-rows-run-south", "shadowgt/scene.py",
           "    ys = y0 + hf.cell_m * np.arange(rows)\n", "    ys = y0 + hf.cell_m * np.arange(rows)[::-1]\n",
           ("tests/test_claims_terrain.py::test_a_tilted_heightfield_casts_the_analytic_shadow[north]",
            "tests/test_claims_terrain.py::test_a_tilted_heightfield_casts_the_analytic_shadow[north-east]"),
           "the terrain mesh reads elevations_m's rows going south (every other terrain test is constant along y)"),
    Mutant("heightfield-height-at-rows-south", "shadowgt/request/ground.py",
           "        z = self.elevations_m\n", "        z = self.elevations_m[::-1]\n",
           ("tests/test_claims_terrain.py::test_the_camera_check_reads_rows_northwards",
            "tests/test_terrain.py::test_cells_split_south_west_to_north_east"),
           "Heightfield.height_at (the camera-above-terrain check) reads the rows going south"),
    Mutant("soba-association-ids-swapped", "shadowgt/instances.py",
           '"object_annotation_id": pair[0], "shadow_annotation_id": pair[1]',
           '"object_annotation_id": pair[1], "shadow_annotation_id": pair[0]',
           ("tests/test_claims_soba.py::test_every_annotation_field_in_process",
            "tests/test_claims_soba.py::test_every_annotation_field_through_the_service"),
           "an association names its shadow annotation as the object and the object as the shadow"),
    Mutant("soba-association-bbox-corners", "shadowgt/instances.py",
           '"bbox": [x0, y0, x1 - x0, y1 - y0]', '"bbox": [x0, y0, x1, y1]',
           ("tests/test_claims_soba.py::test_every_annotation_field_in_process",
            "tests/test_claims_soba.py::test_every_annotation_field_through_the_service"),
           "an association's bbox written as corners instead of COCO's x, y, width, height"),
    Mutant("soba-annotation-names-no-pair", "shadowgt/instances.py",
           '            by_id[a["object_annotation_id"]]["association"] = by_id[a["shadow_annotation_id"]]["association"] = a["id"]\n',
           "",
           ("tests/test_claims_soba.py::test_every_annotation_field_in_process",),
           "an annotation's association is not its pair's id (it held the frame's instance id until issue 24)"),
    Mutant("clear-sky-exposure-per-chunk", "worker/jobs.py",
           "        exposure = _sequence_exposure(job_id, store, request)", "        exposure = None",
           ("tests/test_claims_daylight.py::test_one_exposure_across_the_chunks_of_a_service_job",),
           "each chunk of a clear-sky job exposes its own frames: a chunk's brightest frame is white"),
    Mutant("clear-sky-exposure-per-frame", "shadowgt/pipeline.py",
           "                self._lighting = (k * dni, k * dhi)",
           "                s = np.zeros(n)\n"
           "                s[first:] = np.sin(np.radians(np.clip(base.sun_apparent_elevation_deg, 0.0, None)))\n"
           "                peak = np.where(dni * s + dhi > 0, dni * s + dhi, 1.0)\n"
           "                self._lighting = (dni / peak, dhi / peak)",
           ("tests/test_claims_daylight.py::test_one_exposure_in_process",
            "tests/test_claims_daylight.py::test_one_exposure_across_the_chunks_of_a_service_job"),
           "every clear-sky frame exposed on its own: white ground is white at every hour"),
    Mutant("magnetic-altitude-in-metres", "shadowgt/sun.py",
           "alt=elevation_m / 1000.0", "alt=elevation_m",
           ("tests/test_claims_magnetic.py::test_declination_at_altitude_is_the_published_wmm_value[2012.5-100-80-0--5.63]",
            "tests/test_claims_magnetic.py::test_declination_at_altitude_is_the_published_wmm_value[2027.5-100--80-240-67.93]",
            "tests/test_claims_magnetic.py::test_the_request_s_elevation_reaches_the_model_in_kilometres"),
           "the World Magnetic Model gets the height in metres where it takes kilometres"),
    Mutant("magnetic-model-of-the-snapped-day", "shadowgt/sun.py",
           'epoch = epochs[np.searchsorted(epochs, years, side="right") - 1]',
           'epoch = epochs[np.searchsorted(epochs, np.round(years * 365.25) / 365.25, side="right") - 1]',
           ("tests/test_claims_magnetic.py::test_declination_at_altitude_is_the_published_wmm_value[2025.0-0-80-0-1.28]",
            "tests/test_claims_magnetic.py::test_declination_at_altitude_is_the_published_wmm_value[2025.0-100-0-120--0.15]"),
           "the model is picked for the date snapped to the day grid: 2025.0 gets WMM2020 (0.03-0.78 deg off)"),
    Mutant("pose-residuals-without-the-lens", "shadowgt/pose.py",
           "    projected, _ = cv2.projectPoints(obj, rvec, tvec, k, dist)\n    residual",
           "    projected, _ = cv2.projectPoints(obj, rvec, tvec, k, None)\n    residual",
           ("tests/test_claims_pose.py::test_a_perfect_fit_through_a_lens_has_zero_residuals[pnp]",
            "tests/test_claims_pose.py::test_a_perfect_fit_through_a_lens_has_zero_residuals[ransac]",
            "tests/test_claims_pose.py::test_the_api_reports_zero_residuals_for_a_perfect_fit_through_a_lens"),
           "a pose's residuals reproject through the pinhole, not the lens: a perfect fit reports pixels"),
    Mutant("http-pose-drops-the-lens", "service/routes/camera_poses.py",
           "    dist = body.distortion.opencv() if body.distortion is not None else None", "    dist = None",
           ("tests/test_claims_pose.py::test_the_api_reports_zero_residuals_for_a_perfect_fit_through_a_lens",),
           "POST /v1/camera-poses takes distortion but solves through a pinhole"),
    Mutant("difference-mask-mean-channel", "shadowgt/mask.py",
           "    drop = (shadowless - with_shadows).max(axis=-1)", "    drop = (shadowless - with_shadows).mean(axis=-1)",
           ("tests/test_claims_difference.py::test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel[red-0.2]",
            "tests/test_claims_difference.py::test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel[blue-0.2]"),
           "the difference mask thresholds the mean channel's drop (the default threshold hides it)"),
    Mutant("difference-mask-red-channel", "shadowgt/mask.py",
           "    drop = (shadowless - with_shadows).max(axis=-1)", "    drop = (shadowless - with_shadows)[..., 0]",
           ("tests/test_claims_difference.py::test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel[green-0.2]",
            "tests/test_claims_difference.py::test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel[blue-0.2]"),
           "the difference mask thresholds the red channel alone"),
    Mutant("difference-threshold-ignored", "shadowgt/pipeline.py",
           "            threshold = out.threshold\n", "            threshold = None\n",
           ("tests/test_claims_difference.py::test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel[red-0.33]",
            "tests/test_claims_difference.py::test_explicit_thresholds_on_a_coloured_ground_take_the_largest_channel[red-0.38]"),
           "output.threshold is accepted and the default threshold used instead"),
    # issue 21: the forms of time, clock_offset_s
    Mutant("instants-in-microseconds", "shadowgt/request/time.py",
           'ns[aware] = pd.to_datetime([given[k] for k in aware], utc=True).as_unit("ns").asi8',
           'ns[aware] = pd.to_datetime([given[k] for k in aware], utc=True).asi8',
           ("tests/test_time_forms.py::test_instants_are_sorted_and_kept_once_with_a_warning",
            "tests/test_time_forms.py::test_an_instants_jobs_masks_equal_a_range_jobs_at_the_same_times"),
           "instants with an offset are read as pandas' microseconds and planned as nanoseconds (January 1970)"),
    Mutant("instants-not-sorted", "shadowgt/request/time.py",
           '    order = np.argsort(ns, kind="stable")\n', '    order = np.arange(len(ns))\n',
           ("tests/test_time_forms.py::test_instants_are_sorted_and_kept_once_with_a_warning",
            "tests/test_time_forms.py::test_an_instants_jobs_masks_equal_a_range_jobs_at_the_same_times"),
           "instants are planned in the order given, duplicates kept"),
    Mutant("clock-offset-ignored", "shadowgt/plan.py",
           "        ns = ns + offset\n", "        ns = ns\n",
           ("tests/test_time_forms.py::test_clock_offset_shifts_the_sun_by_exactly_that[2.5]",
            "tests/test_time_forms.py::test_clock_offset_moves_the_daily_window_with_the_true_time",
            "tests/test_time_forms.py::test_post_sun_takes_instants_and_the_offset"),
           "clock_offset_s is accepted and the sun computed at the camera clock's time"),
    Mutant("time-union-internals-in-loc", "shadowgt/request/time.py",
           "        return _form_of(value).model_validate(value, context=info.context)\n",
           "        return handler(value)\n",
           ("tests/test_time_forms.py::test_errors_name_the_field_under_time[time0-time.step_s-field required]",
            "tests/test_time_forms.py::test_api_errors_name_the_field[/v1/jobs]"),
           "the time union is validated by pydantic's smart union: errors name TimeRange and TimeInstants"),
    Mutant("footage-every-s-drifts", "shadowgt/plan.py",
           "        bucket = (ns[frames] - ns[frames[0]]) // step\n",
           "        bucket = (ns[frames] - ns[frames[0]] + step // 2) // step\n",
           ("tests/test_time_forms.py::test_footage_sampling_every_frame_every_n_and_every_s",
            "tests/test_time_forms.py::test_footage_every_s_does_not_drift_with_a_ntsc_rate"),
           "every_s takes the frame nearest each multiple, half a step early, not the first at or after it"),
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
