name: heat-a
heat: {alpha: 0.01, modes: [1, 1]}
