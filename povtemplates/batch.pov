// shadowgt frame batch. Generated from povtemplates/batch.pov: every slot
// below is filled with validated numbers only, never with request text.
#version 3.7;

#declare FrameCount = ${frame_count};
#declare SunDirs = array[FrameCount] { ${sun_dirs} };
#declare Passes = array[FrameCount] { ${passes} };
// Frame K's casters in passes 11, 13 and 15: the instance ids casting shadows (-1 pads a row).
#declare CasterWidth = ${caster_width};
#declare Casters = array[FrameCount][CasterWidth] { ${casters} };
#declare SunIntensities = array[FrameCount] { ${sun_intensities} };
#declare SkyAmbients = array[FrameCount] { ${sky_ambients} };
// Passes 12 to 15 (packed exact masks): frame K holds the passes of PackCounts[K] suns at once.
#declare PackWidth = ${pack_width};
#declare PackCounts = array[FrameCount] { ${pack_counts} };
#declare PackSuns = array[FrameCount][PackWidth] { ${pack_suns} };
#declare PackBits = ${pack_bits};
#declare PackMax = ${pack_max};
// Pass 0: the exact-mask pass. Pass 1: the image with shadows. Pass 2: shadowless.
// Pass 10: instance ids (red = id / 65535). Pass 11: the exact-mask pass with only the instances Casters[K] casting shadows.
// Passes 12 and 13: passes 0 and 11 of several suns in one frame (shadowgt.mask.unpack_exact_mask_passes).
// Passes 14 and 15: only the cast shadows of passes 0 and 11, three times as many suns a frame
// (shadowgt.mask.unpack_cast_shadow_bits).
// Passes 3-5: the sun-independent buffers of deferred shading (shadowgt.shading). Pass 20: depth (shadowgt.depth).
// Pass 21: the nearest occluder (shadowgt.occluder): pass 10's colours seen by one ray a face of OccluderRays.
#declare K = frame_number;
#declare Pass = Passes[K];
#declare SunDir = SunDirs[K];
#declare SunIntensity = SunIntensities[K];
#declare SkyAmbient = SkyAmbients[K];
// Each object (each feature of a buildings object) is preceded by its ObjId, the 1-based instance id
// (shadowgt.instances: dense, scene.objects in order); the ground is 0.
#declare ObjId = 0;

global_settings {
  assumed_gamma 1.0
  max_trace_level ${max_trace_level}
  ambient_light rgb 1
}

${occluder_rays}
#if (Pass = 21)
  // A ray from each face's centroid along its normal (the winding makes it point at the sun); the
  // image's pixel n (one row) is what face n's ray meets first. Pixels beyond the faces stay black.
  camera { mesh_camera { 1 0 mesh { OccluderRays } } }
#else
camera {
  perspective
  location <${cam_x}, ${cam_y}, ${cam_z}>
  direction <${dir_x}, ${dir_y}, ${dir_z}>
  right <${right_x}, ${right_y}, ${right_z}>
  up <${up_x}, ${up_y}, ${up_z}>
}
#end

#if (Pass = 0 | Pass = 11 | Pass = 12 | Pass = 13 | Pass = 14 | Pass = 15)
  // Flat finish with brilliance 0: a channel is exactly 1 where its light
  // reaches a surface facing it and 0 elsewhere, whatever the sun's angle.
  // Red: the sun with shadows. Green: the same sun, shadowless. Blue: any surface.
  background { rgb 0 }
  #if (Pass = 0 | Pass = 11)
    light_source { SunDir * ${light_distance} color rgb <1, 0, 0> parallel point_at <0, 0, 0> }
    light_source { SunDir * ${light_distance} color rgb <0, 1, 0> parallel point_at <0, 0, 0> shadowless }
  #elseif (Pass = 14 | Pass = 15)
    // PackCounts[K] suns, PackBits a channel: red holds suns 0 to PackBits - 1, green the next,
    // blue the rest. Sun J's shadowless light adds 2^(J mod PackBits) / PackMax to its channel and
    // the same light casting shadows takes it off again: a light adds its whole colour or nothing,
    // and reaches only surfaces it faces, so bit J stays set exactly where pass 0's green is and
    // its red is not (a surface that faces sun J and that sun J does not reach: its cast shadow).
    #for (J, 0, PackCounts[K] - 1)
      #declare PackChannel = div(J, PackBits);
      #declare PackWeight = pow(2, J - PackChannel * PackBits) / PackMax;
      #declare PackColour = PackWeight * <(PackChannel = 0 ? 1 : 0), (PackChannel = 1 ? 1 : 0), (PackChannel = 2 ? 1 : 0)>;
      light_source { PackSuns[K][J] * ${light_distance} color rgb PackColour parallel point_at <0, 0, 0> shadowless }
      light_source { PackSuns[K][J] * ${light_distance} color rgb -PackColour parallel point_at <0, 0, 0> }
    #end
  #else
    // PackCounts[K] suns at once. Sun J's two lights weigh 2^J / PackMax, the output's largest
    // value: each light adds its whole colour or nothing, so red and green are integers in the
    // output whose bit J is sun J's pass-0 red and green, exactly.
    #for (J, 0, PackCounts[K] - 1)
      #declare PackWeight = pow(2, J) / PackMax;
      light_source { PackSuns[K][J] * ${light_distance} color rgb <PackWeight, 0, 0> parallel point_at <0, 0, 0> }
      light_source { PackSuns[K][J] * ${light_distance} color rgb <0, PackWeight, 0> parallel point_at <0, 0, 0> shadowless }
    #end
  #end
  // Blue's ambient marks any surface, but in passes 14 and 15 blue holds suns.
  #macro Surface(Paint)
    pigment { rgb 1 }
    finish { ambient rgb <0, 0, (Pass < 14 ? 1 : 0)> emission 0 diffuse 1 brilliance 0 specular 0 phong 0 }
    #if (Pass = 11 | Pass = 13 | Pass = 15)
      #local Casts = false;
      #for (J, 0, CasterWidth - 1)
        #if (Casters[K][J] = ObjId) #local Casts = true; #end
      #end
      #if (!Casts) no_shadow #end
    #end
  #end
#elseif (Pass = 10 | Pass = 21)
  // Unlit flat colour: a pixel's red is exactly the id of the object it sees (0: ground or sky).
  background { rgb 0 }
  #macro Surface(Paint)
    pigment { rgb <ObjId / 65535, 0, 0> }
    finish { ambient 1 emission 0 diffuse 0 specular 0 phong 0 }
  #end
#elseif (Pass = 3 | Pass = 4)
  // Normal buffer: shadowless parallel lights along +x, +y, +z (pass 3) or -x, -y, -z (pass 4),
  // one a channel, Lambert with brilliance 1 and nothing else: a channel is max(0, n . axis),
  // so pass 3 minus pass 4 is the shading normal POV-Ray lights with, to 16-bit precision.
  #declare S = (Pass = 3 ? 1 : -1);
  background { rgb 0 }
  light_source { <S, 0, 0> * ${light_distance} color rgb <1, 0, 0> parallel point_at <0, 0, 0> shadowless }
  light_source { <0, S, 0> * ${light_distance} color rgb <0, 1, 0> parallel point_at <0, 0, 0> shadowless }
  light_source { <0, 0, S> * ${light_distance} color rgb <0, 0, 1> parallel point_at <0, 0, 0> shadowless }
  #macro Surface(Paint)
    pigment { rgb 1 }
    finish { ambient 0 emission 0 diffuse 1 brilliance 1 specular 0 phong 0 }
  #end
#elseif (Pass = 5)
  // Albedo buffer: the pigment alone (ambient 1, no light), black where no surface is hit.
  background { rgb 0 }
  #macro Surface(Paint)
    pigment { Paint }
    finish { ambient 1 emission 0 diffuse 0 specular 0 phong 0 }
  #end
#elseif (Pass = 20)
  // Depth: the distance t from the camera to the surface seen, unlit, in three 16-bit channels: red
  // t / DepthPeriods[0], green and blue the fractions of t / DepthPeriods[1] and t / DepthPeriods[2]
  // (shadowgt.depth puts them together); black where no surface is hit.
  background { rgb 0 }
  #declare DepthPeriods = array[3] { ${depth_periods} };
  #macro Surface(Paint)
    pigment { average pigment_map {
      [1 onion color_map { [0 rgb 0] [1 rgb <3, 0, 0>] } scale DepthPeriods[0] translate <${cam_x}, ${cam_y}, ${cam_z}>]
      [1 onion color_map { [0 rgb 0] [1 rgb <0, 3, 0>] } scale DepthPeriods[1] translate <${cam_x}, ${cam_y}, ${cam_z}>]
      [1 onion color_map { [0 rgb 0] [1 rgb <0, 0, 3>] } scale DepthPeriods[2] translate <${cam_x}, ${cam_y}, ${cam_z}>]
    } }
    finish { ambient 1 emission 0 diffuse 0 specular 0 phong 0 }
  #end
#else
  background { rgb <${sky_r}, ${sky_g}, ${sky_b}> }
  light_source {
    SunDir * ${light_distance} color rgb SunIntensity
    parallel point_at <0, 0, 0>
    #if (Pass = 2) shadowless #end
  }
  #macro Surface(Paint)
    pigment { Paint }
    finish { ambient SkyAmbient emission 0 diffuse 1 specular 0 phong 0 }
  #end
#end
// Surface(Paint) takes a pigment: the masks, object ids and normals above ignore it (flat white or
// the id), the images and the albedo buffer paint with it (a flat colour, or a texture).
#macro Material(Albedo) Surface(pigment { rgb Albedo }) #end

// Texture images (shadowgt.texture), named by index; only passes that paint read the files.
${textures}

plane { y, 0 ${ground_material} }

${objects}
