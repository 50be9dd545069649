name: heat-b
heat: {alpha: 0.02, modes: [1, 2]}
