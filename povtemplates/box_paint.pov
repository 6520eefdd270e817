Surface(pigment {
  // Each face by its normal (box axes): slope y is 1 on the top, 0.5 on the walls;
  // slope x is 0 west, 1 east; slope z is 0 south, 1 north. A value below a map's first
  // entry takes the first pigment, above its last the last.
  slope y
  pigment_map {
    // The bottom (seen only under a floating box): plan view, like the top.
    [0.25 Textures[${index}] scale <${su}, ${sv}, 1> rotate <90, 0, 0> translate <-${hx}, 0, -${hz}>]
    [0.25 slope y pigment_map {
      [0.75 slope x pigment_map {
        [0.25 Textures[${index}] scale <${su}, ${sv}, 1> rotate <0, 90, 0> translate <0, ${yb}, ${hz}>]
        [0.25 slope x pigment_map {
          [0.75 slope z pigment_map {
            [0.5 Textures[${index}] scale <${su}, ${sv}, 1> translate <-${hx}, ${yb}, 0>]
            [0.5 Textures[${index}] scale <-${su}, ${sv}, 1> translate <${hx}, ${yb}, 0>]
          }]
          [0.75 Textures[${index}] scale <${su}, ${sv}, 1> rotate <0, -90, 0> translate <0, ${yb}, -${hz}>]
        }]
      }]
      [0.75 Textures[${index}] scale <${su}, ${sv}, 1> rotate <90, 0, 0> translate <-${hx}, 0, -${hz}>]
    }]
  }
  rotate <0, ${rot_y}, 0> translate <${tx}, ${ty}, ${tz}>
})
