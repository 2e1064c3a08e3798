"""The control law and formation geometry: eqs. (2)-(15) and (22)-(24), the hierarchy,
route memory, the l-psi baseline, the receive side, and the command of a tick. Pure, no I/O."""
