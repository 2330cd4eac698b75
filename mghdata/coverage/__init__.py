"""UAV base stations (paper ``002_…``): the coverage simulator (SINR, RPGM user mobility), its gymnasium env and its
flight log."""
