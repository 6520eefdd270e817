Surface(pigment { Textures[${index}] scale <${sx}, ${sz}, 1> rotate <90, 0, 0> translate <${tx}, 0, ${tz}> })
