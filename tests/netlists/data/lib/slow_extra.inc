.param rslow={rbase*10}
