slope <${nx}, 0, ${nz}> pigment_map { [${threshold} ${rest}] [${threshold} ${same}] }
