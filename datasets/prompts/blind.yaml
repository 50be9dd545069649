# Blind split: written after every parser and lexicon change of this branch, measured
# once, never used to change code, lexicon or table (the held-out split's first failures
# did prompt general parser rules, so its score is optimistic; this one is not).
split: blind
standard:
  - {prompt: "On a wooden shelf, a small glass jar falls.", kind: rigid, material: glass, count: 1, motion: fall, objects: 1}
  - {prompt: "In a classroom, a chalk eraser is thrown.", kind: elastic, material: rubber, count: 1, motion: throw, objects: 1}
  - {prompt: "On a lawn, five rubber balls bounce.", kind: elastic, material: rubber, count: 5, motion: bounce, objects: 1}
  - {prompt: "On a grassy field, a pile of soil collapses.", kind: granular, material: soil, count: 1, motion: collapse, objects: 1}
  - {prompt: "In a kitchen, a jelly pudding wobbles on a plate.", kind: elastic, material: jelly, count: 1, motion: wobble, objects: 2}
  - {prompt: "On a concrete floor, a heavy steel cube falls onto a foam block.", kind: rigid, material: steel, count: 1, motion: fall, objects: 2}
  - {prompt: "On a beach, seawater splashes onto the sand.", kind: fluid, material: water, count: 1, motion: splash, objects: 1}
  - {prompt: "On a snowy slope, a ball of snow rolls down.", kind: snow, material: snow, count: 1, motion: roll, objects: 1}
  - {prompt: "On a tiled floor, a clay pot is dropped from a height of 1.2 m.", kind: plastic, material: clay, count: 1, motion: fall, objects: 1}
  - {prompt: "In a park, a green apple falls from 2 m.", kind: rigid, material: apple, count: 1, motion: fall, objects: 1}
  - {prompt: "On a marble table, a silver ring spins.", kind: rigid, material: gold, count: 1, motion: spin, objects: 1}
  - {prompt: "On a wooden floor, a pile of rice spreads.", kind: granular, material: sugar, count: 1, motion: collapse, objects: 1}
  - {prompt: "In a studio, ketchup is poured onto a plate.", kind: fluid, material: paint, count: 1, motion: pour, objects: 2}
  - {prompt: "On a carpet, two plush bears are tossed.", kind: elastic, material: cloth, count: 2, motion: throw, objects: 1}
  - {prompt: "On a stone path, a lump of wax melts.", kind: plastic, material: butter, count: 1, motion: melt, objects: 1}
free:
  - {prompt: "A wooden crate slides across the icy pavement.", kind: rigid, material: wood, count: 1, motion: slide, objects: 1}
  - {prompt: "A chef drops a lump of dough onto the counter.", kind: plastic, material: dough, count: 1, motion: fall, objects: 1}
  - {prompt: "Three marbles roll down a wooden ramp.", kind: rigid, material: glass, count: 3, motion: roll, objects: 1}
  - {prompt: "Maple syrup is poured onto a waffle.", kind: fluid, material: honey, count: 1, motion: pour, objects: 2}
  - {prompt: "A large snowball smashes into a brick wall.", kind: snow, material: snow, count: 1, motion: squash, objects: 2}
