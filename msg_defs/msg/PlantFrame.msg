# One sample of the plant's signals. Names and order come from the signal catalog at run time,
# so no length is fixed here; values are in the catalog's engineering units.
std_msgs/Header header            # stamp = plant time of the sample
uint64 sequence                   # publisher's counter; a jump means frames were lost
string[] names
float64[] values
uint8[] quality                   # one per value, QUALITY_* below
float64[] age_s                   # one per value (may be empty): seconds since its own scan, at stamp;
                                  # 0 when fresh, NaN when unknown or never received

uint8 QUALITY_GOOD = 0
uint8 QUALITY_STALE = 1           # not received in this frame's scan: the last value, held (see age_s)
uint8 QUALITY_BAD = 2             # the source itself flagged it bad
uint8 QUALITY_MISSING = 3         # never received
