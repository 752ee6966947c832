"""Bundles: versioned, sealed, plain-JSON descriptions of what the runtime runs (standard library only).

:mod:`.seal` (schema version, canonical form, SHA-256 seal, reading and
parsing shared by every kind), :mod:`.filter_bundle` (``kind`` ``"filter"``:
a table of compensator filters, ``docs/bundle.md``) and :mod:`.testbundle`
(``kind`` ``"test"``: a whole RTHS test, ``docs/rths-loops.md``).  Everything
public is re-exported here, so ``from rths_runtime.bundle import load_bundle``
and ``load_test_bundle`` work.
"""

from .filter_bundle import (KINDS, Bundle, FilterSpec, dumps_bundle, filter_bundle, load_bundle, loads_bundle,
                            write_bundle)
from .seal import FS_RTOL, MAX_BYTES, SCHEMA_VERSION, canonical_json, digest, seal
from .testbundle import (CONFIG_OF, DETECTOR_DEFAULTS, REALIZATIONS, ROLES, TEST_KIND, TestBundle, TestError,
                         load_test_bundle, loads_test_bundle, test_bundle_document, write_test_bundle)

__all__ = ["SCHEMA_VERSION", "FS_RTOL", "MAX_BYTES", "canonical_json", "digest", "seal",
           "KINDS", "FilterSpec", "Bundle", "filter_bundle", "dumps_bundle", "write_bundle", "loads_bundle",
           "load_bundle",
           "TEST_KIND", "REALIZATIONS", "ROLES", "CONFIG_OF", "DETECTOR_DEFAULTS", "TestError", "TestBundle",
           "test_bundle_document", "load_test_bundle", "loads_test_bundle", "write_test_bundle"]
