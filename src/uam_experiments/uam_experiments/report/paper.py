"""The paper's numbers (Weng et al. 2025), each with the table or section that states it.

These are the only typed-in numbers of the report; everything of ours is recomputed from the
stored runs every time the report is built.
"""

from typing import Any

PAPER: dict[str, Any] = {
    'motivating': {
        'cite': 'sec. 1 (motivating example, Fig. 1)',
        'average_min_separation_m': -74.1,      # % directional vs uniform OD
        'average_travel_speed_mps': -53.1,
    },
    'table2': {
        'cite': 'Table 2 (sec. 3.2.1)',
        '2d': {'k_jam_per_km2': 75.0, 'k_cr_per_km2': 13.67, 'q_cr_per_s_km': 0.10},
        '3d_100': {'k_jam_per_km2': 200.0, 'k_cr_per_km2': 27.66, 'q_cr_per_s_km': 0.18},
        '3d_200': {'k_jam_per_km2': 300.0, 'k_cr_per_km2': 40.75, 'q_cr_per_s_km': 0.28},
    },
    'table3': {
        'cite': 'Table 3 (sec. 3.2.1)',
        'average_min_separation_m': (153.3, 303.9, 98.2),
        'average_travel_speed_mps': (11.39, 19.39, 70.2),
        'trip_completion_rate_per_s': (0.083, 0.191, 130.0),
        'energy_per_trip_kwh': (0.0148, 0.0114, -23.0),
        'steps_per_wall_s': (0.91, 4.85, 433.0),
    },
    'two_layer': {
        'cite': 'sec. 3.2.2',
        'average_min_separation_m': 56.3,
        'average_travel_speed_mps': 38.9,
        'trip_completion_rate_per_s': 40.1,
    },
    'gap': {'cite': 'sec. 3.2.4, Fig. 15-16', 'max_gap_pct': 1.5, 'picture_size': 10},
    'mfd': {'cite': 'sec. 3.2.1, Fig. 9-11',
            'claim': 'baseline rises then falls past a critical accumulation; the proposed '
                     'framework shows only the ascending (free-flow) phase'},
    'no_fly': {'cite': 'sec. 3.2.3, Fig. 13-14',
               'claim': 'guidance keeps aircraft out of R0, R1, R4 during [2400, 3000] s; '
                        'the sub-cell zone shortens travel compared with closing hexagons'},
    'heatmap': {'cite': 'sec. 3.2.1, Fig. 8',
                'claim': 'guidance reduces accumulation at the intersection and spreads '
                         'traffic more evenly over the regions'},
}
