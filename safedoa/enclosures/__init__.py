"""Stage 3, sound enclosures over boxes: interval and symbolic bounds (`bounds`), affine and
second-order forms (`affine`, `taylor2`), reachable sets of f^j (`reach`), and the network
W_N (`network`) with its bounds (`netbounds`, CROWN)."""
