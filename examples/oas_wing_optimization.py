"""OpenAeroStruct's tutorial aerostructural optimization: minimum spar mass at L = 3 W.

Wing (a) of the OAS references (2 m span, 0.25 m chord, aluminium tube spar of 6 mm radius at 35 %
chord); free: twist (3 control points, +-5 deg), wall thickness (3, 0.1 mm .. 0.9 r), alpha; KS
failure <= 0, thickness <= radius, L = 3 (W0 + m_spar) g. OAS 2.12/SLSQP finds 0.06951 kg at
(num_x, num_y) = (2, 11). Run: python examples/oas_wing_optimization.py [num_y]
"""

import sys

from uav_pyomo.scenarios.wing_case import FlightPoint, WingSurface, wing_case


def main(num_y: int = 11):
    surface = WingSurface(num_x=2, num_y=num_y, span=2.0, root_chord=0.25, twist_cp_deg=(0.0, 0.0, 0.0),
                          t_over_c=0.12, c_max_t=0.3, cd0=0.0, fem_origin=0.35, radius_cp_m=(0.006,),
                          thickness_cp_m=(0.003, 0.003, 0.003), failure="ks", spar_within_airfoil=False)
    point = FlightPoint(alpha_deg=5.0, airspeed_m_s=18.0, density_kg_m3=1.225, reynolds_per_m=1.232257e6,
                        mach=0.0528954, load_factor=3.0)
    case = wing_case(surface, point).require_lift(empty_mass_kg=2.5).minimize_spar_mass()
    case.design(case.wing.twist_cp, -5.0, 5.0, degrees=True)
    case.design(case.spar.thickness_cp, 1e-4, 0.9 * 0.006)
    case.design(case.vlm.alpha, -10.0, 20.0, degrees=True)
    case.solve(tol=1e-9)  # IPOPT, then the independent KKT certificate (raises if not optimal)
    tables = case.tables()
    print("certified optimum:\n" + tables["surface"].to_string(index=False))
    print(tables["spar_elements"].to_string(index=False))
    return case


if __name__ == "__main__":
    main(*map(int, sys.argv[1:]))
