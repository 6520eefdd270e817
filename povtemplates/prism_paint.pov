Surface(pigment {
  // The top (slope y 1) and the bottom (0, seen only under a floating prism) in plan view;
  // the walls (slope y 0.5) by their direction.
  slope y
  pigment_map {
    [0.25 Textures[${index}] scale <${su}, ${sv}, 1> rotate <90, 0, 0> translate <${tx}, 0, ${tz}>]
    [0.25 slope y pigment_map {
      [0.75 ${walls}]
      [0.75 Textures[${index}] scale <${su}, ${sv}, 1> rotate <90, 0, 0> translate <${tx}, 0, ${tz}>]
    }]
  }
})
