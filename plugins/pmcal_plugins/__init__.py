"""pmcal's reference plugins: ``pmcal_plugins.planar5r`` (entry point ``planar-5r``) and ``pmcal_plugins.gough`` (``gough``).

They are registered through the ``pmcal`` entry-point group exactly as a third-party plugin
is; pmcal itself never imports them.
"""
