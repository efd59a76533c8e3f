"""The rig's controller params under an LQR at 200 Hz, shared by the pure controller tests.

The plant is the rig's (config/rig.yaml's masses and length); a test overrides what it is about
(the observer's and the remedies' tests differ only in the cart weight of lqr_q).
"""

from __future__ import annotations

RIG_LQR: dict[str, object] = dict(
    m_c=0.411,
    m_p=0.078,
    L=0.175,
    rate_hz=200.0,
    law='LQR',
    lqr_q=[100.0, 1.0, 10.0, 1.0],
    lqr_r=0.1,
    u_max=10.0,
)
