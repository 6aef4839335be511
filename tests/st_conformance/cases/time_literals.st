(* case: TIME / LTIME / DATE / TOD / DT literals
   expect: t = 93784005, lt = 1500, d = 1705276800, tod = 45296000, dt = 1705322096, s = 'T#1d2h3m4s5ms' *)
PROGRAM Main
VAR_OUTPUT t : TIME; lt : LTIME; d : DATE; tod : TIME_OF_DAY; dt : DATE_AND_TIME; s : STRING; END_VAR
t := T#1d2h3m4s5ms; lt := LTIME#1500ns; d := D#2024-01-15; tod := TOD#12:34:56;
dt := DT#2024-01-15-12:34:56; s := TIME_TO_STRING(t);
END_PROGRAM
