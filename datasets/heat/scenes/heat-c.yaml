name: heat-c
heat: {alpha: 0.005, modes: [2, 3], t_end: 1.0}
