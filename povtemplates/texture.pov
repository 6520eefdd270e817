#if (Pass = 1 | Pass = 2 | Pass = 5)
  #declare Textures[${index}] = pigment { image_map { png "tex${index}.png" gamma srgb interpolate 2 } }
#else
  #declare Textures[${index}] = pigment { rgb 1 }
#end
