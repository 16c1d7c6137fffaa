"""Image maths: small pure numpy functions (comparison, metrics, PNGs). No GL."""
