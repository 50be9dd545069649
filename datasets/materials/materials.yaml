# The knowledge table of everyday materials: noun -> kind, constitutive model and constants.
# Units: E [Pa], density [kg/m^3], friction (Coulomb, against a generic surface), restitution
# (against a hard floor), viscosity_pa_s [Pa s] (fluids; mapped to the PBD solver's XSPH
# coefficient in nodes/plan/knowledge.py). `params` are the kind's solver parameters.
# `ref` names an entry of `references` below (where each value comes from); where a row's
# value is a choice inside a measured range, `note` says so. Rigid rows keep E and nu for
# the record (the rigid solver does not read them).
references:
  etb_E: "Engineering ToolBox, Young's Modulus, Tensile Strength and Yield Strength Values for some Materials, https://www.engineeringtoolbox.com/young-modulus-d_417.html"
  etb_rho: "Engineering ToolBox, Densities of Solids, https://www.engineeringtoolbox.com/density-solids-d_1265.html"
  etb_mu: "Engineering ToolBox, Friction and Friction Coefficients for various Materials, https://www.engineeringtoolbox.com/friction-coefficients-d_778.html"
  etb_nu: "Engineering ToolBox, Poisson's Ratio, https://www.engineeringtoolbox.com/poissons-ratio-d_1224.html"
  crc: "CRC Handbook of Chemistry and Physics, 97th ed. (2016): densities and viscosities of liquids"
  callister: "W. D. Callister, Materials Science and Engineering: An Introduction, 9th ed., Table 6.1 and App. B"
  cross99: "R. Cross, The bounce of a ball, Am. J. Phys. 67, 222 (1999): restitution of balls on hard floors"
  gibson: "L. J. Gibson, M. F. Ashby, Cellular Solids, 2nd ed., CUP 1997: polymer foams E 1e4-1e7 Pa"
  gelatin: "C. Czerner, L. A. Fasce, J. F. Martucci, R. Ruseckaite, P. M. Frontini, Deformation and fracture behavior of physical gelatin gel systems, Food Hydrocolloids 60 (2016): E 1e3-1e5 Pa"
  stomakhin13: "A. Stomakhin, C. Schroeder, L. Chai, J. Teran, A. Selle, A material point method for snow simulation, ACM TOG 32(4) 2013: E0 1.4e5 Pa, nu 0.2, theta_c 2.5e-2, theta_s 7.5e-3, xi 10, rho 400"
  klar16: "G. Klar, T. Gast, A. Pradhana, C. Fu, C. Schroeder, C. Jiang, J. Teran, Drucker-Prager elastoplasticity for sand animation, ACM TOG 35(4) 2016: E 3.537e5 Pa, nu 0.3, friction angle 30-35 deg"
  soils: "J. E. Bowles, Foundation Analysis and Design, 5th ed., Table 2-7 (soil moduli: loose sand 1e7-2.5e7 Pa, soft clay 2e6-1.5e7 Pa) and Table 2-6 (angles of friction)"
  physgaussian: "T. Xie et al., PhysGaussian: Physics-Integrated 3D Gaussians for Generative Dynamics, CVPR 2024 (supplement: plasticine, jelly, metal, sand parameters)"
  dough: "M. Dobraszczyk, M. P. Morgenstern, Rheology and the breadmaking process, J. Cereal Sci. 38 (2003): dough E 1e3-1e5 Pa, yield stress ~ 1e2-1e3 Pa"
  plasticine: "J. P. Hoehn et al. / Tanner: plasticine (modelling clay) E 1e5-1e6 Pa, yield stress 1e3-1e4 Pa (Adams et al., Powder Technol. 1997; PhysGaussian suppl.)"
  honey: "S. Yanniotis, S. Skaltsi, S. Karaburnioti, Effect of moisture content on the viscosity of honey, J. Food Eng. 72 (2006): 2-20 Pa s at 20 C"
  oils: "Engineering ToolBox, Absolute (dynamic) viscosities of liquids, https://www.engineeringtoolbox.com/absolute-viscosity-liquids-d_1259.html"
  ice: "P. V. Hobbs, Ice Physics, OUP 1974: E 9e9 Pa, nu 0.33, rho 917; ice-on-ice friction 0.02-0.1"
  food: "S. Sahin, S. G. Sumnu, Physical Properties of Foods, Springer 2006 (densities; fruit flesh E 1e6-1e7 Pa; cheese, butter)"
  tofu: "tofu and soft gels: Lu, Carter, Chung, Food Research Intl. 2009 (tofu E 1e4-5e4 Pa); values inside the range"
materials:
  # --- rigid: stiff solids (E far beyond what an MPM step resolves; they bounce as bodies)
  - {name: steel, kind: rigid, model: rigid, E: 2.0e11, nu: 0.30, density: 7850, friction: 0.5, restitution: 0.6, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: iron, kind: rigid, model: rigid, E: 2.1e11, nu: 0.29, density: 7870, friction: 0.5, restitution: 0.55, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: aluminium, aliases: [aluminum], kind: rigid, model: rigid, E: 6.9e10, nu: 0.33, density: 2700, friction: 0.45, restitution: 0.55, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: copper, aliases: [brass, bronze], kind: rigid, model: rigid, E: 1.17e11, nu: 0.34, density: 8960, friction: 0.5, restitution: 0.5, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: gold, aliases: [silver], kind: rigid, model: rigid, E: 7.9e10, nu: 0.42, density: 19300, friction: 0.5, restitution: 0.4, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: metal, aliases: [metallic, chrome], kind: rigid, model: rigid, E: 1.5e11, nu: 0.3, density: 7000, friction: 0.5, restitution: 0.55, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}, note: "generic metal: between aluminium and steel"}
  - {name: wood, aliases: [wooden, oak, pine, timber], kind: rigid, model: rigid, E: 1.1e10, nu: 0.35, density: 700, friction: 0.45, restitution: 0.5, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: glass, aliases: [glassy, crystal], kind: rigid, model: rigid, E: 7.0e10, nu: 0.22, density: 2500, friction: 0.4, restitution: 0.7, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: ceramic, aliases: [porcelain, china], kind: rigid, model: rigid, E: 3.0e11, nu: 0.22, density: 2400, friction: 0.5, restitution: 0.6, ref: {E: callister, nu: callister, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: stone, aliases: [rock, granite, pebble], kind: rigid, model: rigid, E: 5.0e10, nu: 0.25, density: 2650, friction: 0.6, restitution: 0.45, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: marble, kind: rigid, model: rigid, E: 5.5e10, nu: 0.27, density: 2700, friction: 0.4, restitution: 0.6, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: concrete, aliases: [brick, cement], kind: rigid, model: rigid, E: 3.0e10, nu: 0.2, density: 2400, friction: 0.6, restitution: 0.3, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: plastic, aliases: [plastics, acrylic, abs, polystyrene], kind: rigid, model: rigid, E: 2.5e9, nu: 0.37, density: 1050, friction: 0.35, restitution: 0.65, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: ice, aliases: [icy], kind: rigid, model: rigid, E: 9.0e9, nu: 0.33, density: 917, friction: 0.05, restitution: 0.4, ref: {E: ice, nu: ice, density: ice, friction: ice, restitution: cross99}}
  - {name: bone, aliases: [ivory], kind: rigid, model: rigid, E: 1.8e10, nu: 0.3, density: 1900, friction: 0.5, restitution: 0.5, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: cardboard, aliases: [paper, carton], kind: rigid, model: rigid, E: 3.0e9, nu: 0.3, density: 690, friction: 0.5, restitution: 0.2, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: apple, aliases: [fruit, pear, potato], kind: rigid, model: rigid, E: 5.0e6, nu: 0.3, density: 850, friction: 0.5, restitution: 0.3, ref: {E: food, nu: food, density: food, friction: etb_mu, restitution: cross99}, note: "fruit flesh: E 1e6-1e7 Pa, rigid at clip time scales"}
  - {name: billiard, aliases: [resin, phenolic], kind: rigid, model: rigid, E: 5.0e9, nu: 0.35, density: 1700, friction: 0.2, restitution: 0.9, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  # --- elastic: soft solids resolved by MLS-MPM
  - {name: rubber, aliases: [rubbery, latex], kind: elastic, model: neo_hookean, E: 2.0e6, nu: 0.45, density: 1100, friction: 0.8, restitution: 0.8, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}, note: "soft rubber at the low end of 1e6-1e8 Pa (toy balls)"}
  - {name: jelly, aliases: [jello, gelatin, gelatine, gummy, jellied], kind: elastic, model: fixed_corotated, E: 5.0e4, nu: 0.3, density: 1050, friction: 0.4, restitution: 0.1, ref: {E: gelatin, nu: gelatin, density: crc, friction: etb_mu, restitution: gelatin}}
  - {name: foam, aliases: [sponge, spongy, foamy], kind: elastic, model: neo_hookean, E: 1.0e5, nu: 0.25, density: 50, friction: 0.7, restitution: 0.3, ref: {E: gibson, nu: gibson, density: gibson, friction: etb_mu, restitution: gibson}}
  - {name: silicone, aliases: [elastomer], kind: elastic, model: neo_hookean, E: 1.0e6, nu: 0.45, density: 1100, friction: 0.7, restitution: 0.6, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}}
  - {name: tofu, aliases: [pudding, custard], kind: elastic, model: fixed_corotated, E: 3.0e4, nu: 0.3, density: 1050, friction: 0.4, restitution: 0.05, ref: {E: tofu, nu: tofu, density: food, friction: etb_mu, restitution: tofu}}
  - {name: marshmallow, aliases: [soft], kind: elastic, model: neo_hookean, E: 2.0e4, nu: 0.2, density: 500, friction: 0.6, restitution: 0.2, ref: {E: gibson, nu: gibson, density: food, friction: etb_mu, restitution: gibson}, note: "a food foam: inside the foam range"}
  - {name: cloth, aliases: [fabric, plush, stuffed, cushion, pillow], kind: elastic, model: neo_hookean, E: 5.0e4, nu: 0.3, density: 200, friction: 0.8, restitution: 0.1, ref: {E: gibson, nu: gibson, density: gibson, friction: etb_mu, restitution: gibson}, note: "stuffed objects behave as soft foam"}
  - {name: balloon, aliases: [inflatable], kind: elastic, model: neo_hookean, E: 3.0e5, nu: 0.4, density: 150, friction: 0.6, restitution: 0.7, ref: {E: etb_E, nu: etb_nu, density: etb_rho, friction: etb_mu, restitution: cross99}, note: "an air-filled shell as a light solid: effective density"}
  - {name: tennis, aliases: [felt], kind: elastic, model: neo_hookean, E: 5.0e5, nu: 0.4, density: 400, friction: 0.6, restitution: 0.75, ref: {E: cross99, nu: etb_nu, density: cross99, friction: etb_mu, restitution: cross99}}
  # --- plastic: permanent deformation (von Mises)
  - {name: clay, aliases: [mud], kind: plastic, model: stvk_hencky, E: 3.0e5, nu: 0.35, density: 1800, friction: 0.8, restitution: 0.0, params: {yield_stress: 5.0e3, hardening: 0.3}, ref: {E: soils, nu: soils, density: etb_rho, friction: etb_mu, yield_stress: soils}, note: "soft, wet clay: below the soil table's soft clay (a modelling clay)"}
  - {name: plasticine, aliases: [playdough, play-doh, modelling clay, modeling clay], kind: plastic, model: stvk_hencky, E: 2.0e5, nu: 0.35, density: 1500, friction: 0.8, restitution: 0.0, params: {yield_stress: 3.0e3, hardening: 0.5}, ref: {E: plasticine, nu: plasticine, density: plasticine, friction: etb_mu, yield_stress: plasticine}}
  - {name: dough, aliases: [bread, pastry], kind: plastic, model: stvk_hencky, E: 5.0e4, nu: 0.4, density: 1200, friction: 0.8, restitution: 0.0, params: {yield_stress: 8.0e2, hardening: 0.1}, ref: {E: dough, nu: dough, density: food, friction: etb_mu, yield_stress: dough}}
  - {name: butter, aliases: [cheese, wax], kind: plastic, model: stvk_hencky, E: 1.0e5, nu: 0.4, density: 920, friction: 0.3, restitution: 0.0, params: {yield_stress: 2.0e3, hardening: 0.2}, ref: {E: food, nu: food, density: food, friction: etb_mu, yield_stress: food}}
  - {name: putty, aliases: [slime], kind: plastic, model: stvk_hencky, E: 3.0e4, nu: 0.4, density: 1100, friction: 0.8, restitution: 0.0, params: {yield_stress: 5.0e2, hardening: 0.0}, ref: {E: plasticine, nu: plasticine, density: etb_rho, friction: etb_mu, yield_stress: plasticine}, note: "softer than plasticine"}
  - {name: aluminium foil, aliases: [foil, tin], kind: plastic, model: stvk_hencky, E: 5.0e5, nu: 0.33, density: 900, friction: 0.5, restitution: 0.0, params: {yield_stress: 1.0e4, hardening: 1.0}, ref: {E: physgaussian, nu: etb_nu, density: etb_rho, friction: etb_mu, yield_stress: physgaussian}, note: "thin crumpling metal as an effective soft plastic solid (PhysGaussian's metal setting)"}
  # --- granular: Drucker-Prager
  - {name: sand, aliases: [sandy], kind: granular, model: drucker_prager, E: 3.5e5, nu: 0.3, density: 1600, friction: 0.7, restitution: 0.0, params: {friction_angle: 33.0, cohesion: 0.0}, ref: {E: klar16, nu: klar16, density: soils, friction: soils, friction_angle: soils}}
  - {name: gravel, aliases: [pebbles], kind: granular, model: drucker_prager, E: 5.0e5, nu: 0.3, density: 1800, friction: 0.8, restitution: 0.0, params: {friction_angle: 40.0, cohesion: 0.0}, ref: {E: klar16, nu: klar16, density: soils, friction: soils, friction_angle: soils}}
  - {name: soil, aliases: [dirt, earth], kind: granular, model: drucker_prager, E: 3.0e5, nu: 0.3, density: 1300, friction: 0.8, restitution: 0.0, params: {friction_angle: 30.0, cohesion: 0.02}, ref: {E: klar16, nu: klar16, density: soils, friction: soils, friction_angle: soils}}
  - {name: sugar, aliases: [salt, rice, grain, grains, beans], kind: granular, model: drucker_prager, E: 3.0e5, nu: 0.3, density: 850, friction: 0.6, restitution: 0.0, params: {friction_angle: 32.0, cohesion: 0.0}, ref: {E: klar16, nu: klar16, density: food, friction: etb_mu, friction_angle: food}}
  - {name: flour, aliases: [powder, dust], kind: granular, model: drucker_prager, E: 2.0e5, nu: 0.3, density: 600, friction: 0.7, restitution: 0.0, params: {friction_angle: 38.0, cohesion: 0.05}, ref: {E: klar16, nu: klar16, density: food, friction: etb_mu, friction_angle: food}}
  - {name: coffee grounds, aliases: [coffee], kind: granular, model: drucker_prager, E: 2.0e5, nu: 0.3, density: 400, friction: 0.7, restitution: 0.0, params: {friction_angle: 36.0, cohesion: 0.0}, ref: {E: klar16, nu: klar16, density: food, friction: etb_mu, friction_angle: food}}
  # --- snow: Stomakhin 2013
  - {name: snow, aliases: [snowy, snowball], kind: snow, model: stomakhin13, E: 1.4e5, nu: 0.2, density: 400, friction: 0.6, restitution: 0.0, params: {theta_c: 0.025, theta_s: 0.0075, hardening: 10.0}, ref: {E: stomakhin13, nu: stomakhin13, density: stomakhin13, friction: etb_mu, theta_c: stomakhin13, theta_s: stomakhin13, hardening: stomakhin13}}
  - {name: wet snow, aliases: [slush], kind: snow, model: stomakhin13, E: 1.0e5, nu: 0.2, density: 500, friction: 0.5, restitution: 0.0, params: {theta_c: 0.019, theta_s: 0.0075, hardening: 10.0}, ref: {E: stomakhin13, nu: stomakhin13, density: stomakhin13, friction: etb_mu, theta_c: stomakhin13, theta_s: stomakhin13, hardening: stomakhin13}, note: "Stomakhin 2013's wetter (lower critical compression) variant"}
  - {name: powder snow, aliases: [fresh snow], kind: snow, model: stomakhin13, E: 1.4e5, nu: 0.2, density: 200, friction: 0.6, restitution: 0.0, params: {theta_c: 0.025, theta_s: 0.005, hardening: 10.0}, ref: {E: stomakhin13, nu: stomakhin13, density: stomakhin13, friction: etb_mu, theta_c: stomakhin13, theta_s: stomakhin13, hardening: stomakhin13}}
  # --- fluid: PBF
  - {name: water, aliases: [watery, liquid, rain], kind: fluid, model: pbf, density: 1000, friction: 0.1, restitution: 0.0, viscosity_pa_s: 1.0e-3, params: {cohesion: 0.0, surface_tension: 0.0}, ref: {density: crc, viscosity_pa_s: crc}}
  - {name: honey, aliases: [syrup, molasses], kind: fluid, model: pbf, density: 1420, friction: 0.3, restitution: 0.0, viscosity_pa_s: 5.0, params: {cohesion: 0.5, surface_tension: 0.2}, ref: {density: honey, viscosity_pa_s: honey}}
  - {name: milk, aliases: [juice, coffee drink, tea, soda], kind: fluid, model: pbf, density: 1030, friction: 0.1, restitution: 0.0, viscosity_pa_s: 2.0e-3, params: {cohesion: 0.0, surface_tension: 0.0}, ref: {density: crc, viscosity_pa_s: crc}}
  - {name: oil, aliases: [olive oil, oily], kind: fluid, model: pbf, density: 910, friction: 0.05, restitution: 0.0, viscosity_pa_s: 8.0e-2, params: {cohesion: 0.1, surface_tension: 0.05}, ref: {density: oils, viscosity_pa_s: oils}}
  - {name: paint, aliases: [ink, sauce, ketchup], kind: fluid, model: pbf, density: 1200, friction: 0.2, restitution: 0.0, viscosity_pa_s: 1.0, params: {cohesion: 0.3, surface_tension: 0.1}, ref: {density: oils, viscosity_pa_s: oils}}
  - {name: lava, aliases: [magma, molten], kind: fluid, model: pbf, density: 2600, friction: 0.3, restitution: 0.0, viscosity_pa_s: 100.0, params: {cohesion: 0.5, surface_tension: 0.1}, ref: {density: crc, viscosity_pa_s: crc}, note: "basaltic lava 1e2-1e3 Pa s"}
