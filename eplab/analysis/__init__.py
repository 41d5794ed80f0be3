"""Analysis of the section map: its returns, periodic points, separatrices, resonance domains."""
