Textures[${index}] scale <${su}, ${sv}, 1> matrix <${rx}, 0, ${rz}, 0, 1, 0, ${nx}, 0, ${nz}, ${tx}, ${ty}, ${tz}>
