"""The time step as named stages over one :class:`~morphorod_core.state.ShootState`:
``driver.py`` calls sense → remodel → grow → equilibrate (``mechanics/equilibrium.py``) → sense,
then commits; each stage is a function of the parameters and the state (docs/design.md)."""
