#declare Textures = array[${count}];
