"""Reading and writing other tools' formats (:mod:`ems.interop.fastsim`: FASTSim 3)."""
