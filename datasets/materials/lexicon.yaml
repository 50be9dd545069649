# The lexicon the prompt parser and the plan read (data only; sources in docs/plan.md).
# Built from the development prompts in datasets/prompts/dev.yaml only; the held-out suite
# (datasets/prompts/heldout.yaml) was written afterwards and never used to add words here.

# Object nouns -> shape template, largest extent [m], extents ratio (x, y, z; y up),
# default material row (null: decided by the prompt's material words, else `default_material`).
nouns:
  ball: {template: sphere, size_m: 0.2, material: rubber}
  sphere: {template: sphere, size_m: 0.2, material: null}
  orb: {template: sphere, size_m: 0.2, material: glass}
  marble: {template: sphere, size_m: 0.03, material: glass}
  bead: {template: sphere, size_m: 0.02, material: plastic}
  egg: {template: sphere, size_m: 0.06, ratio: [0.75, 1.0, 0.75], material: ceramic}
  apple: {template: sphere, size_m: 0.08, material: apple}
  orange: {template: sphere, size_m: 0.08, material: apple}
  tomato: {template: sphere, size_m: 0.07, material: apple}
  pumpkin: {template: sphere, size_m: 0.35, ratio: [1.0, 0.8, 1.0], material: apple}
  melon: {template: sphere, size_m: 0.25, material: apple}
  snowball: {template: sphere, size_m: 0.16, material: snow}
  cube: {template: box, size_m: 0.2, material: null}
  box: {template: box, size_m: 0.25, ratio: [1.0, 0.8, 0.8], material: cardboard}
  block: {template: box, size_m: 0.2, ratio: [1.0, 0.6, 0.6], material: wood}
  brick: {template: box, size_m: 0.22, ratio: [1.0, 0.3, 0.48], material: concrete}
  slab: {template: box, size_m: 0.3, ratio: [1.0, 0.2, 1.0], material: null}
  crate: {template: box, size_m: 0.4, material: wood}
  die: {template: box, size_m: 0.04, material: plastic}
  dice: {template: box, size_m: 0.04, material: plastic}
  domino: {template: box, size_m: 0.05, ratio: [0.5, 1.0, 0.2], material: wood}
  book: {template: box, size_m: 0.24, ratio: [0.7, 0.15, 1.0], material: cardboard}
  cylinder: {template: cylinder, size_m: 0.2, material: null}
  can: {template: cylinder, size_m: 0.12, ratio: [0.55, 1.0, 0.55], material: aluminium}
  log: {template: cylinder, size_m: 0.4, ratio: [0.3, 1.0, 0.3], material: wood}
  puck: {template: cylinder, size_m: 0.076, ratio: [1.0, 0.33, 1.0], material: rubber}
  coin: {template: cylinder, size_m: 0.025, ratio: [1.0, 0.1, 1.0], material: metal}
  disc: {template: cylinder, size_m: 0.15, ratio: [1.0, 0.15, 1.0], material: plastic}
  disk: {template: cylinder, size_m: 0.15, ratio: [1.0, 0.15, 1.0], material: plastic}
  column: {template: box, size_m: 0.3, ratio: [0.5, 1.0, 0.5], material: null}
  tower: {template: box, size_m: 0.3, ratio: [0.5, 1.0, 0.5], material: null}
  pillar: {template: cylinder, size_m: 0.3, ratio: [0.45, 1.0, 0.45], material: null}
  capsule: {template: capsule, size_m: 0.2, ratio: [0.4, 1.0, 0.4], material: plastic}
  pill: {template: capsule, size_m: 0.02, ratio: [0.4, 1.0, 0.4], material: plastic}
  bottle: {template: cylinder, size_m: 0.25, ratio: [0.32, 1.0, 0.32], material: plastic}
  cup: {template: cylinder, size_m: 0.1, ratio: [0.8, 1.0, 0.8], material: ceramic}
  mug: {template: cylinder, size_m: 0.1, ratio: [0.8, 1.0, 0.8], material: ceramic}
  jar: {template: cylinder, size_m: 0.15, ratio: [0.7, 1.0, 0.7], material: glass}
  vase: {template: cylinder, size_m: 0.3, ratio: [0.4, 1.0, 0.4], material: ceramic}
  bowl: {template: cylinder, size_m: 0.18, ratio: [1.0, 0.4, 1.0], material: ceramic}
  plate: {template: cylinder, size_m: 0.25, ratio: [1.0, 0.08, 1.0], material: ceramic}
  cone: {template: cone, size_m: 0.2, material: null}
  torus: {template: torus, size_m: 0.2, ratio: [1.0, 0.35, 1.0], material: null}
  ring: {template: torus, size_m: 0.15, ratio: [1.0, 0.3, 1.0], material: metal}
  donut: {template: torus, size_m: 0.1, ratio: [1.0, 0.4, 1.0], material: dough}
  doughnut: {template: torus, size_m: 0.1, ratio: [1.0, 0.4, 1.0], material: dough}
  duck: {template: duck, size_m: 0.12, material: rubber}
  bear: {template: sphere, size_m: 0.25, material: cloth}
  teddy: {template: sphere, size_m: 0.25, material: cloth}
  toy: {template: sphere, size_m: 0.15, material: plastic}
  pillow: {template: box, size_m: 0.5, ratio: [1.0, 0.25, 0.7], material: cloth}
  cushion: {template: box, size_m: 0.4, ratio: [1.0, 0.3, 1.0], material: cloth}
  sponge: {template: box, size_m: 0.12, ratio: [1.0, 0.4, 0.65], material: foam}
  mattress: {template: box, size_m: 1.0, ratio: [1.0, 0.15, 0.7], material: foam}
  cake: {template: cylinder, size_m: 0.25, ratio: [1.0, 0.5, 1.0], material: marshmallow}
  pudding: {template: cylinder, size_m: 0.12, ratio: [1.0, 0.8, 1.0], material: tofu}
  loaf: {template: box, size_m: 0.25, ratio: [1.0, 0.5, 0.5], material: dough}
  bun: {template: sphere, size_m: 0.1, ratio: [1.0, 0.6, 1.0], material: dough}
  statue: {template: box, size_m: 0.4, ratio: [0.4, 1.0, 0.4], material: stone}
  snowman: {template: sphere, size_m: 0.5, material: snow}
  rock: {template: sphere, size_m: 0.2, ratio: [1.0, 0.7, 0.85], material: stone}
  pebble: {template: sphere, size_m: 0.04, ratio: [1.0, 0.6, 0.8], material: stone}
  boulder: {template: sphere, size_m: 0.8, ratio: [1.0, 0.8, 0.9], material: stone}
  balloon: {template: sphere, size_m: 0.3, material: balloon}
# Quantity nouns: "a X of MATERIAL" gives the material's object in this form.
quantities:
  pile: {template: cone, size_m: 0.3, ratio: [1.0, 0.6, 1.0]}
  heap: {template: cone, size_m: 0.3, ratio: [1.0, 0.6, 1.0]}
  mound: {template: cone, size_m: 0.3, ratio: [1.0, 0.6, 1.0]}
  lump: {template: sphere, size_m: 0.15, ratio: [1.0, 0.8, 0.9]}
  chunk: {template: box, size_m: 0.15}
  piece: {template: box, size_m: 0.15}
  blob: {template: sphere, size_m: 0.15}
  glob: {template: sphere, size_m: 0.12}
  drop: {template: sphere, size_m: 0.1}
  droplet: {template: sphere, size_m: 0.05}
  splash: {template: sphere, size_m: 0.15}
  stream: {template: emitter, size_m: 0.06}
  jet: {template: emitter, size_m: 0.04}
  pool: {template: box, size_m: 0.4, ratio: [1.0, 0.2, 1.0]}
  puddle: {template: box, size_m: 0.3, ratio: [1.0, 0.1, 1.0]}
  bucket: {template: box, size_m: 0.25, ratio: [1.0, 1.0, 1.0]}
  column: {template: box, size_m: 0.3, ratio: [0.5, 1.0, 0.5]}
  tower: {template: box, size_m: 0.3, ratio: [0.5, 1.0, 0.5]}
  block: {template: box, size_m: 0.2}
  cube: {template: box, size_m: 0.2}
  ball: {template: sphere, size_m: 0.18}
  sphere: {template: sphere, size_m: 0.18}
  slab: {template: box, size_m: 0.3, ratio: [1.0, 0.2, 1.0]}
  bar: {template: box, size_m: 0.2, ratio: [1.0, 0.3, 0.4]}
  sheet: {template: box, size_m: 0.3, ratio: [1.0, 0.05, 1.0]}
  cylinder: {template: cylinder, size_m: 0.2}
  wall: {template: box, size_m: 0.4, ratio: [1.0, 0.8, 0.25]}
# The form a bare material noun takes ("water splashes", "sand collapses").
material_forms:
  fluid: {template: box, size_m: 0.25, ratio: [0.6, 1.0, 0.6]}
  granular: {template: box, size_m: 0.3, ratio: [0.5, 1.0, 0.5]}
  snow: {template: sphere, size_m: 0.18}
  plastic: {template: sphere, size_m: 0.15, ratio: [1.0, 0.8, 0.9]}
  elastic: {template: box, size_m: 0.2}
  rigid: {template: box, size_m: 0.2}
# A noun with no material word and no default: this row.
default_material: plastic
# Curated lexical hierarchy for nouns outside the table and `nouns` (used when WordNet is
# not installed): noun -> a more general noun that is known. The plan records the chain.
hypernyms:
  kettlebell: weight
  dumbbell: weight
  weight: metal
  anvil: metal
  bolt: metal
  nut: metal
  key: metal
  spoon: metal
  pan: metal
  pot: metal
  hammer: metal
  bell: metal
  cannonball: ball
  basketball: ball
  football: ball
  soccerball: ball
  volleyball: ball
  baseball: ball
  softball: ball
  golfball: ball
  bowling: ball
  superball: ball
  globe: sphere
  bubble: balloon
  gumdrop: jelly
  gummy: jelly
  jellyfish: jelly
  flan: pudding
  cheesecake: cake
  muffin: cake
  cupcake: cake
  cookie: dough
  pizza: dough
  pretzel: dough
  croissant: dough
  bagel: doughnut
  candle: butter
  soap: butter
  crayon: butter
  tire: rubber
  tyre: rubber
  eraser: rubber
  boot: rubber
  shoe: rubber
  glove: cloth
  sock: cloth
  towel: cloth
  blanket: cloth
  doll: toy
  figurine: toy
  robot: toy
  car: toy
  truck: toy
  lego: toy
  pen: plastic
  pencil: wood
  stick: wood
  branch: wood
  plank: wood
  board: wood
  chair: wood
  stool: wood
  table: wood
  lamp: glass
  bulb: glass
  window: glass
  lens: glass
  teacup: cup
  teapot: ceramic
  tile: ceramic
  skull: bone
  shell: bone
  banana: apple
  peach: apple
  plum: apple
  lemon: apple
  lime: apple
  cherry: apple
  grape: apple
  carrot: apple
  onion: apple
  cabbage: apple
  coconut: stone
  walnut: stone
  chestnut: stone
  cobblestone: stone
  crystal: glass
  diamond: glass
  ruby: glass
  iceberg: ice
  icicle: ice
  cube_of_ice: ice
  avalanche: snow
  snowdrift: snow
  snowflake: snow
  beach: sand
  dune: sand
  sandcastle: sand
  mudball: clay
  pottery: clay
  sculpture: clay
  smoothie: milk
  yogurt: milk
  cream: milk
  gravy: sauce
  soup: water
  wave: water
  waterfall: water
  river: water
  rain: water
  oilspill: oil
# Agents: a sentence's subject that does the action to the object ("someone pours water").
agents: [someone, somebody, person, child, kid, boy, girl, man, woman, player, hand, dog, cat, people, he, she, i, we, you, they, robot arm, chef, cook]
# Motion verbs (lemmas) -> the motion they mean; particles ("down", "off") refine it.
motions:
  fall: fall
  drop: fall
  plummet: fall
  tumble: fall
  descend: fall
  land: fall
  sink: fall
  bounce: bounce
  rebound: bounce
  throw: throw
  toss: throw
  hurl: throw
  fling: throw
  launch: throw
  lob: throw
  shoot: throw
  fly: throw
  kick: push
  roll: roll
  slide: slide
  glide: slide
  skid: slide
  push: push
  shove: push
  nudge: push
  hit: throw
  strike: throw
  crash: throw
  collide: throw
  smash: squash
  slam: squash
  squash: squash
  squish: squash
  flatten: squash
  splat: squash
  splash: splash
  spill: splash
  pour: pour
  flow: pour
  stream: pour
  drip: pour
  trickle: pour
  collapse: collapse
  crumble: collapse
  slump: collapse
  topple: collapse
  spread: collapse
  melt: melt
  sag: melt
  ooze: melt
  droop: melt
  spin: spin
  rotate: spin
  twirl: spin
  wobble: wobble
  jiggle: wobble
  wiggle: wobble
  rest: rest
  sit: rest
  lie: rest
  stand: rest
# Irregular verb forms the grammar-only parser lemmatises (regular -s/-ed/-ing are rules).
irregular:
  fell: fall
  fallen: fall
  threw: throw
  thrown: throw
  flew: fly
  flown: fly
  hit: hit
  struck: strike
  shot: shoot
  lay: lie
  lies: lie
  lying: lie
  sat: sit
  stood: stand
  spun: spin
  sank: sink
  sunk: sink
  slid: slide
  flung: fling
  dice: dice
  leaves: leaf
  knives: knife
  loaves: loaf
# Backgrounds: words of the "In/On ..." clause -> surface, surroundings, lighting.
surfaces:
  wood: [wooden, wood, table, desk, floor, parquet, deck, workbench, counter, shelf]
  grass: [grass, grassy, lawn, meadow, field, park, garden, yard, backyard, pasture]
  concrete: [concrete, pavement, street, sidewalk, road, asphalt, parking, driveway, garage, stone, plaza]
  tiles: [tile, tiles, tiled, kitchen, bathroom, marble]
  sand: [sand, sandy, beach, desert, dune, playground]
  snow: [snow, snowy, winter, slope, mountain, arctic, frozen]
  carpet: [carpet, rug, carpeted, bedroom, nursery, mat]
  water_edge: [lake, pond, river, shore, lakeside, riverbank, poolside, pool]
  plain: [studio, void, white, lab, laboratory, gallery, stage]
surface_material: {wood: wood, grass: soil, concrete: concrete, tiles: ceramic, sand: sand, snow: snow, carpet: cloth, water_edge: sand, plain: plastic}
surface_texture: {wood: wood, grass: grass, concrete: concrete, tiles: tiles, sand: sand, snow: plain, carpet: plain, water_edge: sand, plain: plain}
surface_color: {wood: [0.55, 0.38, 0.22], grass: [0.3, 0.55, 0.2], concrete: [0.6, 0.6, 0.58], tiles: [0.85, 0.85, 0.82], sand: [0.86, 0.77, 0.55], snow: [0.95, 0.96, 0.98], carpet: [0.55, 0.2, 0.2], water_edge: [0.75, 0.7, 0.55], plain: [0.85, 0.85, 0.85]}
surroundings:
  room: [room, kitchen, bedroom, office, living, bathroom, table, desk, indoors, indoor, house, studio, lab, laboratory, counter, shelf, workbench, gallery, nursery, garage, classroom]
  walls: [walls, wall, corridor, hallway, courtyard, alley, box, tank, container]
  open_sky: [park, garden, field, meadow, lawn, beach, desert, street, road, outdoors, outside, lake, pond, river, mountain, slope, yard, backyard, plaza, sidewalk, shore, pasture, arctic, dune, playground, parking]
lighting:
  default: {direction: [0.3, 0.85, 0.43], color: [1.0, 0.97, 0.92], ambient: 0.35}
  sunny: {direction: [0.3, 0.9, 0.3], color: [1.0, 0.96, 0.88], ambient: 0.3}
  sunset: {direction: [0.9, 0.2, 0.38], color: [1.0, 0.6, 0.35], ambient: 0.25}
  dusk: {direction: [0.9, 0.2, 0.38], color: [0.8, 0.55, 0.5], ambient: 0.2}
  night: {direction: [0.2, 0.9, 0.4], color: [0.55, 0.6, 0.8], ambient: 0.1}
  overcast: {direction: [0.0, 1.0, 0.0], color: [0.85, 0.87, 0.9], ambient: 0.6}
  dim: {direction: [0.3, 0.85, 0.43], color: [0.8, 0.75, 0.7], ambient: 0.15}
  bright: {direction: [0.3, 0.85, 0.43], color: [1.0, 1.0, 1.0], ambient: 0.5}
lighting_words: {sunny: sunny, sunlit: sunny, sun: sunny, summer: sunny, sunset: sunset, evening: sunset, dusk: dusk, twilight: dusk, night: night, moonlit: night, dark: night, overcast: overcast, cloudy: overcast, foggy: overcast, rainy: overcast, dim: dim, dimly: dim, candlelit: dim, bright: bright, brightly: bright}
colours:
  red: [0.85, 0.12, 0.1]
  crimson: [0.7, 0.05, 0.15]
  scarlet: [0.9, 0.15, 0.05]
  orange: [0.95, 0.5, 0.1]
  yellow: [0.95, 0.85, 0.15]
  golden: [0.9, 0.72, 0.2]
  green: [0.2, 0.7, 0.25]
  lime: [0.55, 0.85, 0.2]
  teal: [0.1, 0.55, 0.55]
  cyan: [0.15, 0.8, 0.85]
  blue: [0.15, 0.3, 0.85]
  navy: [0.08, 0.12, 0.45]
  purple: [0.55, 0.2, 0.7]
  violet: [0.6, 0.3, 0.8]
  pink: [0.95, 0.5, 0.7]
  magenta: [0.85, 0.15, 0.6]
  brown: [0.5, 0.32, 0.18]
  beige: [0.85, 0.78, 0.62]
  white: [0.95, 0.95, 0.95]
  black: [0.08, 0.08, 0.08]
  grey: [0.5, 0.5, 0.5]
  gray: [0.5, 0.5, 0.5]
  silvery: [0.75, 0.75, 0.78]
  transparent: [0.85, 0.92, 0.95]
  clear: [0.85, 0.92, 0.95]
# Size words -> factor on the noun's size.
sizes: {tiny: 0.35, little: 0.6, small: 0.6, mini: 0.5, miniature: 0.4, medium: 1.0, large: 1.6, big: 1.5, huge: 2.5, giant: 3.0, enormous: 3.0, massive: 2.5, tall: 1.5, short: 0.7}
numbers: {a: 1, an: 1, one: 1, single: 1, two: 2, pair: 2, couple: 2, both: 2, three: 3, four: 4, five: 5, six: 6, several: 3, some: 3, few: 3, many: 5}
