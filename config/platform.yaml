# The platform as the controller knows it (its nominal model). Sources: docs/parameters.md.
platform:
  geometry:
    # Paper Table 1 gives the radii; the joint angles are our choice (design notes section 6):
    # leg i joins base joint i to top joint i.
    base_radius_m: 0.35
    top_radius_m: 0.24
    base_angles_deg: [-10.0, 10.0, 110.0, 130.0, 230.0, 250.0]
    top_angles_deg: [-50.0, 50.0, 70.0, 170.0, 190.0, 290.0]
    leg_min_m: 0.65            # Table 1
    leg_max_m: 0.95            # Table 1
    home_leg_m: 0.80           # mid-stroke: home height 0.7672 m
  mass_kg: 25.0                # Table 1, mass of top
  inertia_kgm2: [0.45, 0.49, 0.71]   # Table 1, Ixx Iyy Izz about the centre of mass
  com_offset_m: [0.0, 0.0, 0.0]      # nominal centre of mass in the platform frame
  gravity_mps2: 9.81
