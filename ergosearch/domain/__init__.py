"""The water and where things are in it: the domain (water polygon, open-sea box, projection), the
target areas and m0 from them, GeoJSON geometry, and times in UTC since the loss."""

from ergosearch.domain.areas import initial_density, sample_targets
from ergosearch.domain.geometry import Domain, Projection, geojson_domain, rectangle_domain

__all__ = ["Domain", "Projection", "geojson_domain", "rectangle_domain", "initial_density", "sample_targets"]
