# Development prompts: the lexicon (datasets/materials/lexicon.yaml) and the parser were
# built and tuned against these. They are NOT part of the accuracy floor; the held-out
# suite (heldout.yaml) is. Expected fields: kind and material of the first (moving)
# object, its count, the motion, and the number of object groups.
split: dev
prompts:
  - {prompt: "On a wooden table, two red rubber balls fall from a height of 2 m and bounce.", kind: elastic, material: rubber, count: 2, motion: fall, objects: 1}
  - {prompt: "A red rubber ball falls onto a wooden table and bounces", kind: elastic, material: rubber, count: 1, motion: fall, objects: 1}
  - {prompt: "In a park, a steel ball falls onto a jelly cube.", kind: rigid, material: steel, count: 1, motion: fall, objects: 2}
  - {prompt: "On the beach, a pile of sand collapses.", kind: granular, material: sand, count: 1, motion: collapse, objects: 1}
  - {prompt: "In a kitchen, honey is poured onto a plate.", kind: fluid, material: honey, count: 1, motion: pour, objects: 2}
  - {prompt: "A tiny glass marble rolls down a grassy hill.", kind: rigid, material: glass, count: 1, motion: roll, objects: 1}
  - {prompt: "On a snowy field, a large snowball is thrown at a wooden crate.", kind: snow, material: snow, count: 1, motion: throw, objects: 2}
  - {prompt: "A kettlebell drops onto a foam mattress.", kind: rigid, material: metal, count: 1, motion: fall, objects: 2}
  - {prompt: "On a tiled floor, a lump of plasticine melts into a heap.", kind: plastic, material: plasticine, count: 1, motion: melt, objects: 1}
  - {prompt: "On a wooden floor, a jelly cube wobbles.", kind: elastic, material: jelly, count: 1, motion: wobble, objects: 1}
  - {prompt: "In a bathroom, a column of water collapses.", kind: fluid, material: water, count: 1, motion: collapse, objects: 1}
  - {prompt: "On a concrete floor, a ball of clay is squashed.", kind: plastic, material: clay, count: 1, motion: squash, objects: 1}
  - {prompt: "On a lawn, three wooden blocks are pushed.", kind: rigid, material: wood, count: 3, motion: push, objects: 1}
  - {prompt: "On an icy lake, a hockey puck slides.", kind: elastic, material: rubber, count: 1, motion: slide, objects: 1}
  - {prompt: "A snowball falls from 1.5 m onto the grass.", kind: snow, material: snow, count: 1, motion: fall, objects: 1}
  - {prompt: "In a studio, a blue foam cube is tossed.", kind: elastic, material: foam, count: 1, motion: throw, objects: 1}
  - {prompt: "On a desk, a pair of dice is thrown.", kind: rigid, material: plastic, count: 2, motion: throw, objects: 1}
  - {prompt: "A glass bottle falls onto a rubber mat and bounces.", kind: rigid, material: glass, count: 1, motion: fall, objects: 1}
  - {prompt: "On a wooden deck, a blob of slime oozes.", kind: plastic, material: putty, count: 1, motion: melt, objects: 1}
  - {prompt: "In a garden, a stream of water is poured into a bowl.", kind: fluid, material: water, count: 1, motion: pour, objects: 2}
