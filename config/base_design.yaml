# Base design of the paper (Bhovad & Li, Table 1).  SI units: m, kg, s, rad.
geometry:
  n: 9               # nodes along x (>= 2)
  m: 9               # nodes along y (>= 2)
  a: 0.016           # m, crease length a (> 0)
  b: 0.010           # m, crease length b (> 0)
  gamma_deg: 48.0    # deg, facet sector angle, (0, 90)
  theta_deg: 60.0    # deg, fold angle between facets and the x-y plane, (0, 90)
materials:
  node_mass: 0.007           # kg per node
  k_s: 100.0                 # N/m, bar stiffness at rest length (EA = k_s * l0)
  k_crease: 0.2525           # N/(m rad), passive crease, per unit length
  k_crease_actuated: 1.0     # N/(m rad), input/feedback creases (k_c^a)
  k_facet: 10.0              # N/(m rad), facet diagonals (K_f)
  zeta: 0.2                  # damping ratio
  gravity: 9.81              # m/s^2 along -z
  hinge_model: energy        # 'energy' (conservative, default) or 'paper' (literal eq. 4)
  damping: bar               # 'bar' (per bar, Origami Simulator) or 'node' (the paper's v_avg form)
  node_mass_range: null      # [low, high] kg: nodal masses drawn uniformly (Table 3: [0.001, 0.05])
  k_crease_range: null       # [low, high] N/(m rad): passive crease stiffnesses drawn uniformly
  variation_seed: 0          # seed of those draws
boundary:
  preset: rollers            # free | rollers | table | support_321 | clamp_x0 | clamp_x_edges | clamp_perimeter | pin_corners
  extra_fixed: []            # additional node ids held in x, y and z (i + n*j)
imperfection: null           # e.g. {chi: 0.0064, length: 0.064, seed: 0, components: xyz}
simulation:
  dt: 0.001                  # s, sample (control) period (paper: 1 ms)
  substeps: auto             # DKD steps per sample: auto (fewest odd k with (dt/k) omega_max <= 1.5) or odd int
  integrator: verlet         # verlet (fixed step) | rk45 (adaptive reference)
  strain_limit: 0.5          # |bar strain| that counts as divergence
  wrap_margin: 0.02          # rad; a fold angle this close to 0/2pi counts as divergence
  rtol: 1.0e-8               # rk45 only
  atol: 1.0e-11              # rk45 only
