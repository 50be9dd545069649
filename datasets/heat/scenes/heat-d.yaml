name: heat-d
heat: {alpha: 0.01, modes: [3, 1]}
init: {noise: 0.01}
