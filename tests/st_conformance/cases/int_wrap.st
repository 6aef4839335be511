(* case: integers wrap at their IEC width (two's complement, as CODESYS / TwinCAT)
   expect: i = -32768, u = 65535, b = 4, d = -2147483648, si = 127, us = 0 *)
PROGRAM Main
VAR_OUTPUT i : INT := 32767; u : UINT; b : BYTE := 250; d : DINT := 2147483647; si : SINT; us : USINT := 255; END_VAR
i := i + 1; u := u - 1; b := b + 10; d := d + 1; si := -129; us := us + 1;
END_PROGRAM
